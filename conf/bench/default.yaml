what: cells          # which benchmark: cells sim train head simulate export
repeats: 20         # timed repetitions (medians are reported)
head_batch: 256        # bench head: frames per forward / forward+backward
head_height: 78        # bench head: frame height (px), the lineage crop
head_width: 200        # bench head: frame width (px)
head_repeats: null     # bench head: timed repetitions (null = repeats)
head_bf16: false       # bench head: also time forced bf16 autocast + channels_last (slow where bf16 is emulated)
head_policy_batch: 125 # bench head: cars in the closed-loop policy-step timing (0 = skip it)
steer: expert           # bench simulate: who steers the cars | expert: roadsim's noise-free expert, while each policy computes its command on the same frames (no car leaves the road, so every episode runs its full length) | policy: the (untrained) policies, which crash within seconds
simulate_vista: auto     # bench simulate: the first network in roadsim, VISTA in-process and VISTA's worker (sim=external) on a small grid | auto: where VISTA imports (else one line why) | true: required | false: never
vista_episodes: 4        # bench simulate: cars (noise 0) of that VISTA grid
vista_steps: 60          # bench simulate: steps of that VISTA grid (the trace is a roadsim recording of steps + 2 s unless sim=vista gives sim.traces)
simulate_external: true  # bench simulate: also drive the first network through the reference roadsim worker (sim=external) and time the protocol per batched step
train_sizes: [[48, 128], [78, 200]]  # bench train: frame sizes (H, W) timed besides the data's own ([] = the data's only)
train_cells: all     # bench train: also one NCP-19 network of each of these cells beside the experiment's (all = every registered cell, [] = none)
train_parts: true    # bench train: also time one train step of the first network by part (gather, augment, head, cell, loss, backward, optimiser), the head's with FLOPs and % of the FMA peak
