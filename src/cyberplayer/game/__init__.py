"""The multi-agent mirror game itself: the HKB oscillator and the virtual trainers'
optimal control (physics), motor signatures, interaction graphs, the paper's VTs, one step
of a mixed group (``engine``) and whole simulated trials (``simulation``)."""
