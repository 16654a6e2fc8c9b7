"""morphdistill: multi-morphology controllers for voxel soft robots.

The pipeline of Mertan & Cheney (GECCO 2024): explore a task with MAP-Elites over 5x5 voxel bodies,
distill the map's controllers into one, and investigate the distilled controller. Importing this
package is cheap: evogym, torch, dask and plotting load only when a stage needs them.
"""

__version__ = "0.1.0"
