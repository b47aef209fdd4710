name: lstm             # registry name of the cell (synbench.neurons)
solver: null           # discrete-time cell: no ODE solver
constraint: softplus   # unused by lstm (no positive parameters); kept for a uniform model schema
