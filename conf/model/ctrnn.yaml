name: ctrnn            # registry name of the cell (synbench.neurons)
