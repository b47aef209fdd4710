name: random           # registry name of the wiring (synbench.neurons.wirings)
motor: 1               # motor neurons (outputs; the first state entries)
density: 0.25          # fraction of all possible synapses drawn (exactly round(density * candidates))
self_connections: true # whether i -> i synapses are candidates
