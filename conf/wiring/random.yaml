name: random            # registry name of the wiring (synbench.neurons.wirings)
