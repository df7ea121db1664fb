"""Code the tests share (no test module imports another): small engine scenes (``bodies``),
scene TOML blocks and the tiny punch scene (``scene_blocks``), the FMU hosts (``fmu_hosts``, the
C host's source in ``c_host/``), the paths of the shipped scenes and ridges (``shipped``)."""
