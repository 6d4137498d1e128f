"""The paper's experiments as seeded commands: training grids, their tables and plots.

This stage sits above learning and protocols: a run trains a network (torch), evaluates
it offline and physically, then runs a protocol with it. Runs are cached by their
settings, so a table reuses the runs another table made (the SAM ablation's ``none`` row
is the data-efficiency experiment's MLGSL K = 2 run).
"""
