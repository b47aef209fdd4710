name: ncp            # registry name of the wiring (synbench.neurons.wirings)
