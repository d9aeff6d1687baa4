"""The target's measurement (issue 28): per frame its length, height, range and bearing with
their uncertainty (:mod:`edge.measure.frame`), per target over time (:mod:`.track`), as CSV
rows (:mod:`.table`) and as a Foxglove scene (:mod:`.scene`). Pure computation on arrays
(numpy and cv2): no I/O, clocks or config loading; ``auv-edge measure``
(edge.runtime.measure, its one caller of a recording) reads recordings and writes the files."""
