name: lstm            # registry name of the cell (synbench.neurons)
