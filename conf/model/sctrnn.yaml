name: sctrnn            # registry name of the cell (synbench.neurons)
