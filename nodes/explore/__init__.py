"""``explore.*``: the paper's spatial exploration: a 3D occupancy map of the workspace and a configuration map
per stiffness state, from the live time series (pose, stiffness, distance, temperature).

The paper's robot receives "time-series data (t0, t1, ..., tn) including current position, control
parameter, stiffness, and distance values" and builds "a three-dimensional configuration map that
distinguishes between unstructured and manipulatable areas".  Here that is two maps, fed one tick
at a time by the ``explore.map`` node:

* an **occupancy grid** of the workspace (what is where): voxels in log-odds, free along each IR
  ray and occupied at its hit, as in the standard occupancy-grid method;
* a **configuration map** per stiffness state (where the robot can go): bins over yaw and pitch,
  each reachable, blocked by contact, or unexplored.

One module per idea:

* :mod:`.occupancy`: :class:`~.occupancy.OccupancyGrid` (the inverse sensor model, an exact ray
  traversal vectorised over all rays, clamping) and :class:`~.occupancy.OccupancyView`, its
  snapshot on a wire;
* :mod:`.configmap`: :class:`~.configmap.ConfigurationMap` and how a bin's state is decided;
* :mod:`.series`: the time series, one row per recorded tick;
* :mod:`.store`: the map file (``.npz``, atomic writes, checked when read back), so that an
  exploration resumes where it stopped;
* :mod:`.cloud`: the occupied voxels as PLY and GLB;
* :mod:`.figure`: the figure like the paper's: the occupied voxels in 3D beside one
  configuration heat map per stiffness state;
* :mod:`.map_node`: the ``explore.map`` node.

The classes work without a graph::

    from flowgraph_nodes.explore.occupancy import OccupancyGrid
    grid = OccupancyGrid([-0.5, -0.5, 0.0], [0.5, 0.5, 1.0], voxel=0.01)
    grid.integrate(origins, directions, distances, max_range=0.8)    # (n, 3), (n, 3), (n,)
    grid.occupied()                                                  # (K, 3) voxel centres

Importing this package imports nothing else: numpy comes with the modules, matplotlib and
trimesh only when a figure or a GLB is written.
"""
