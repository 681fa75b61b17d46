"""The experiment pipeline: train runs, evaluate them, tabulate, plot, sweep grids, the demo."""
