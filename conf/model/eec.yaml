name: eec            # registry name of the cell (synbench.neurons)
