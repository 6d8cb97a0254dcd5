"""ISO 9283 path and pose tests: the characteristics (``characteristics``), the test cube, its
plane, points and paths (``cube``), and the runs and their report (``run``)."""
