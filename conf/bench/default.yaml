what: cells          # which benchmark: cells sim train head simulate
repeats: 20         # timed repetitions (medians are reported)
head_batch: 256        # bench head: frames per forward / forward+backward
head_height: 78        # bench head: frame height (px), the lineage crop
head_width: 200        # bench head: frame width (px)
head_repeats: null     # bench head: timed repetitions (null = repeats)
head_bf16: false       # bench head: also time forced bf16 autocast + channels_last (slow where bf16 is emulated)
head_policy_batch: 125 # bench head: cars in the closed-loop policy-step timing (0 = skip it)
simulate_external: true  # bench simulate: also drive the first network through the reference roadsim worker (sim=external) and time the protocol per batched step
train_sizes: [[48, 128], [78, 200]]  # bench train: frame sizes (H, W) timed besides the data's own ([] = the data's only)
