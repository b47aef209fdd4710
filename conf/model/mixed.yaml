name: mixed            # registry name of the cell (synbench.neurons)
