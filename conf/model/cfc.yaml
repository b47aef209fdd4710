name: cfc            # registry name of the cell (synbench.neurons)
