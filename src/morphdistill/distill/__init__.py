"""Distillation, step 2 of the pipeline: many teachers (a MAP-Elites map's elites) into one student.

* `teachers`: pick teachers from a map run (all, top:K%, spread:N, best:N).
* `dataset`: replay every teacher with noise, pool the (observation, action) pairs, split 80/20 and
  store them in HDF5; per-batch conversion to the transformer and modular views.
* `train`: the student's training loop (Adam, MSE, checkpoints, bit-exact resume).
* `assess`: student against teachers on the teachers' bodies, with the paper's statistics.

Nothing heavy is imported here; each submodule loads numpy, h5py, torch or scipy as it needs them.
"""
