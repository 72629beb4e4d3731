"""detect: the joint fault detector (numpy only) and its measurement on policy rollouts.

Owns `features` (per-step evidence against a one-joint model), `net` (the MLP classifier),
`detector` (the streaming `Detector`) and `measure` (accuracy, delay, false alarms on rollouts).
`features`, `net` and `detector` import numpy only; `measure` uses `sim` and `evaluate`.
"""
