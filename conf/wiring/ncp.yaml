name: ncp              # registry name of the wiring (synbench.neurons.wirings)
presets:               # NCP layer sizes and fan-outs keyed by network size (docs/science.md §2); add a key for another size
  19:
    inter: 12              # inter neurons (layer 2)
    command: 6             # command neurons (layer 3, recurrent)
    motor: 1               # motor neurons (outputs; the first state entries)
    sensory_fanout: 6      # synapses from each sensory feature to distinct inter neurons
    inter_fanout: 4        # synapses from each inter neuron to distinct command neurons
    recurrent_command: 6   # command -> command synapses, drawn without replacement
    motor_fanin: 6         # synapses into each motor neuron from distinct command neurons
  64:
    inter: 42              # inter neurons (layer 2)
    command: 21            # command neurons (layer 3, recurrent)
    motor: 1               # motor neurons (outputs)
    sensory_fanout: 20     # decision (paper gives none): 64*20 + 42*9 + 21 + 21 = 1700 synapses
    inter_fanout: 9        # synapses from each inter neuron to distinct command neurons
    recurrent_command: 21  # = number of command neurons, as in NCP-19
    motor_fanin: 21        # every command neuron feeds the motor neuron
