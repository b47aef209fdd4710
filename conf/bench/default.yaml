what: cells          # which benchmark: cells sim train head simulate
repeats: 20         # timed repetitions (medians are reported)
