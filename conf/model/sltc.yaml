name: sltc            # registry name of the cell (synbench.neurons)
