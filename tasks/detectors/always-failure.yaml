# Baseline: answers "failure" for every sample. Balanced accuracy 0.5 on every two-class
# subset, failure recall 1.0 on reflect; the floor each detector is read against.
detector: always-failure
paper_name: always-failure
family: baseline
description: Constant "failure" answer; no model.
backend: baseline
backend_options:
  mode: always_failure
notes: Runs the whole pipeline (media, prompt, parser, scoring) without a model.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
