"""Orbital physics, the project's ground floor (numpy, scipy, astropy, pymsis; no project import):
the Earth's constants (:mod:`orbit.constants`), the frames N -> GCRS -> ITRS and geodetic
coordinates (:mod:`orbit.frames`), the atmosphere models (:mod:`orbit.atmosphere`), gravity
(:mod:`orbit.gravity`), two-body relations (:mod:`orbit.twobody`), the capsule's propagation to the
ground (:mod:`orbit.propagation`) and the rigid-rod release estimates (:mod:`orbit.release`).
Conventions and measured accuracies: ``docs/entry.md``."""
