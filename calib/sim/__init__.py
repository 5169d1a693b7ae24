"""Synthetic world for training and testing: procedural streets, LiDAR and camera models, sequences, writers.

Entry points: ``calib.sim.sampler.SimSampler`` (training samples), ``calib.sim.sequence.simulate_drive``
(frames along a trajectory), ``calib.sim.writers.make_log`` / ``make_dataset`` (files on disk),
``calib.sim.dataset.SimDataset`` (torch). Submodules import open3d lazily; this package imports nothing heavy.
"""
