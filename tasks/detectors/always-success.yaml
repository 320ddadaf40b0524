# Baseline: answers "success" for every sample (balanced accuracy 0.5; reflect recall 0.0).
detector: always-success
paper_name: always-success
family: baseline
description: Constant "success" answer; no model.
backend: baseline
backend_options:
  mode: always_success
notes: Runs the whole pipeline (media, prompt, parser, scoring) without a model.
# No authors' failure-detection code: the generic FailBench protocol.
upstream: none
deviations: []
