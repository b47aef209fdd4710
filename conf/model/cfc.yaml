name: cfc              # registry name of the cell (synbench.neurons)
solver: null           # closed-form cell: no ODE solver
elapsed_time: 1.0      # time t in the closed-form gate S(z_a t + z_b)
