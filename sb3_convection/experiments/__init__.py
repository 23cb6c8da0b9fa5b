"""Command-line jobs: the demo, training from RL-zoo style configs, evaluation, with their metrics and plots."""
