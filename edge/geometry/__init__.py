"""Calibration sets per depth band, rectification maps, and the flat-port refraction model.

* :mod:`edge.geometry.refraction` -- pure numpy flat-port camera model (the simulator's truth).
* :mod:`edge.geometry.calibration` -- :class:`CalibrationSet` / :class:`Band` and their TOML file.
* :mod:`edge.geometry.calibrate` -- OpenCV stereo calibration, one per distance band.
* :mod:`edge.geometry.rectify` -- :class:`BandRectifier` (precomputed maps) and
  :class:`BandSelector` (hysteresis on the target's median depth).
"""
