name: fully            # registry name of the wiring (synbench.neurons.wirings)
motor: 1               # motor neurons (outputs; the first state entries)
self_connections: true # include the i -> i synapses (Table I counts them)
