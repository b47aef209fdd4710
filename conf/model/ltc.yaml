name: ltc            # registry name of the cell (synbench.neurons)
