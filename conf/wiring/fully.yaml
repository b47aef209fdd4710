name: fully            # registry name of the wiring (synbench.neurons.wirings)
