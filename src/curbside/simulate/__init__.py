"""Simulated streets and sensors with full ground truth.

``params`` declares the street's and the ride's parameters (a light module without numba: the
CLI builds its options from it), ``scene`` generates a street (ground height field + analytic
primitives + agents + markings), ``raycast`` holds the numba kernels, ``ride`` rides it with a VLP-16 on a bicycle, ``scan`` makes
a georeferenced labelled cloud of a whole street, ``truth`` writes files; the airborne, phone and
UAV platforms live in ``als``, ``phone`` and ``uav``. Import the submodules directly (this package
imports nothing heavy on its own)::

    from curbside.simulate.scene import generate_street
    from curbside.simulate.ride import simulate_ride
"""

__all__ = ["params", "scene", "raycast", "ride", "scan", "truth", "readme"]
