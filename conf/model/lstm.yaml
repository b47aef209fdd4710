name: lstm             # registry name of the cell (synbench.neurons)
solver: null           # discrete-time cell: no ODE solver
