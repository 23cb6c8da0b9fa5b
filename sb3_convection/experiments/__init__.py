"""Command-line jobs (demo, and later train / evaluate / report) with their metrics and plots."""
