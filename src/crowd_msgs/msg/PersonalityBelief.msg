# The estimator's belief over the representative personalities for one tracked person.
uint32 track_id            # the TrackedAgent.track_id this belief belongs to
float32[] probabilities    # P(phi = grid[j]), j over the M personalities of personality/grid; sums to 1
Pen expected_pen           # sum_j probabilities[j] * grid[j]
float64 entropy_nats       # -sum_j p_j ln p_j (nats); ln M for a uniform belief
uint32 num_updates         # observations folded into this belief so far
