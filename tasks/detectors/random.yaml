# Baseline: a seeded coin per sample, drawn from a hash of (seed, sample_id), so the answer to a
# sample does not depend on order, batching, sharding or resuming. Override with
# --model-args seed=1,p_success=0.3.
detector: random
paper_name: random
family: baseline
description: Seeded random "success"/"failure" answer; no model.
backend: baseline
backend_options:
  mode: random
  seed: 0
  p_success: 0.5
notes: Expected balanced accuracy 0.5 on every subset.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
