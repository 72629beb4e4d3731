"""train: the TD3 training run: the jitted iteration and the host loop around it.

Owns the iteration (`iteration`, `trainer`, `state`), populations and stopping, fault mixing,
multi-device sharding (`distributed`), the run directory (`run_dir`, `run_log`, `checkpoint`),
presets and train.py's flag table (`flags`), compile helpers (`compile_cache`, `background`)
and the run's final eval (`final_eval`). May import every other subpackage; none imports it.
"""
