"""sim_hw: the emulated e-puck hardware and the emulated world around it (PyBullet).

It stands in for the real robots and their surroundings: the hardware interface of
each e-puck (:mod:`sim_hw.hardware`), its self-test against the specification
(:mod:`sim_hw.selftest`), and the generator of the object-interaction dataset of
thesis §4.3 (:mod:`sim_hw.dataset`). It may import ``onboard``; ``onboard`` never
imports it.
"""

__all__: list[str] = []
