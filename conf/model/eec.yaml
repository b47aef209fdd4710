name: eec              # registry name of the cell (synbench.neurons)
solver: fused          # ODE solver: fused (semi-implicit) | euler | rk4 | saturated_euler (sltc, sctrnn only)
ode_unfolds: 6         # solver sub-steps per frame (dt = elapsed_time / ode_unfolds)
elapsed_time: 1.0      # time one frame advances the ODE (ncps: 1)
constraint: softplus   # positivity of conductances/capacitances: softplus (at run time) | clamp (after each step)
state_clip: 0.0        # clip the state to +-state_clip after each sub-step (0 = off)
epsilon: 1.0e-8        # added to the fused solver's denominator (ncps)
gap_init: [0.001, 0.1]  # uniform init range of the gap-junction conductances g
