# The embedded default: a small FailBench built by the real builder from generated fixture
# trees (failbench_hf/builder/mini.py), cached after the first build. Offline; used by
# `failbench demo` and the tests.
include: _failbench_template_yaml
task: failbench_mini
dataset:
  path: mini
  split: test
subsets: all
