"""The workflows the front door (dmdbench.api) and the command line (dmdbench.cli) call: one
run through the controller (run), several rates (compare), the trade-off sweep (tradeoff),
sweeps on Dask (sweep), the effects plan (plan) and the swap-in check (selftest)."""
