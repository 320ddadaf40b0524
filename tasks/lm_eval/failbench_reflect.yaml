# FailBench subset reflect (real, 30 samples in the paper; failbench_hf/subsets.py).
include: _default_template_yaml
task: failbench_reflect
dataset_name: reflect
# One class only: scored by its failure recall (the template's failure_recall), left out of
# every macro.
