"""The paper's method as pure math: numpy arrays in, arrays out; no I/O, no clocks, no sockets.

- ``navigation``  sphere-world navigation function (eq. 8-10)
- ``blend``       the human weight r(p) and the mixed-initiative leader command (eq. 11-13)
- ``ppc``         prescribed-performance bounds and the transformed errors (eq. 14-17)
- ``law``         the decentralized distance law (eq. 18-21) and the whole-fleet controller step
- ``rigidity``    rigidity matrix, realizations, flip ambiguities (eq. 3-6, Lemma 1)
- ``graphs``      the shipped formation graphs
- ``frames``      body/heading-frame rotations the law's outputs need (eq. 21)
- ``checks``      can a scenario be flown? every assumption checked on a :class:`checks.CheckSpec`
- ``replan``      fly on after a vehicle is lost: the formation re-planned over the rest, PPC restart

The bottom layer. May import: the standard library, numpy, scipy. Never imports anything else of ours.
"""
