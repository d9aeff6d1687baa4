"""Meshes from point clouds, export side (``auv-edge export --mesh``), never on the hot path.

* :mod:`edge.mesh.poisson` -- the one place PyMeshLab (the optional ``[mesh]`` extra) is
  imported: outlier removal, normals toward the camera, screened Poisson, density trimming,
  PLY in and out.
* :mod:`edge.mesh.fuse` -- pure numpy: the /tf chain of a recording as 4x4 poses, several
  frames' clouds merged in one frame.
* :mod:`edge.mesh.export` -- a recording -> one coloured PLY mesh per frame (or per N frames).
"""
