name: lrc              # registry name of the cell (synbench.neurons): liquid resistance-capacitance (Farsang et al. 2024)
solver: null           # none: the cell advances itself (its elastance scales each sub-step; synbench.neurons.lrc)
ode_unfolds: 3         # sub-steps per frame (dt' = elapsed_time / ode_unfolds): 3 of the authors' steps, one per synaptic layer of an NCP (decision D39)
elapsed_time: 3.0      # time one frame advances the ODE: dt' = 1, the authors' step (they run 1 unfold of dt 1 a frame; D39)
constraint: clamp      # positivity of g_l, w, tau, delta: clamp after each step (the authors' NonNeg) | softplus (at run time)
state_clip: 0.0        # unused by lrc (its state is bounded: synbench.neurons.bounds)
epsilon: 1.0e-8        # unused by lrc
fast: true             # use the fused kernel on the CPU (synbench.neurons.fast_lrc; false: the torch path)
elastance: interp      # the step's elastance: interp (dt', the authors' default) | asymmetric (S(z) dt') | symmetric ((S(z + delta) - S(z - delta)) dt'), z = [x~, v] W_e + b_e
forget_gate: true      # decay S(f) from the w synapses (true) or a per-neuron rate tau (false)
update: explicit       # v <- v + eps v' (explicit) | (v + eps v_l tanh g) / (1 + eps S(f)) (hybrid; needs forget_gate)
lr: 1.0e-3             # this cell's peak learning rate, in place of train.lr (decision D38: at 3e-3 NCP-19 LRC reached val MSE 1.2-7.9 and crashed 10/40 noise-free; at 1e-3 0.63-0.83, 0/40)
