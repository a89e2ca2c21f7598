"""nmpnn-design: design and verification of adaptive neural-network output
feedback controllers for uncertain non-minimum-phase nonlinear systems.

Implements, checks and goes beyond the method of "Adaptive stabilization of
non-minimum phase nonlinear systems using neural networks" (the paper in
``shared/paper``).  See the README for a tour.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("nmpnn-design")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+local"

from .errors import (AssumptionError, CertificateError, InputError,  # noqa: F401
                     NmpnnError, SimulationError, SolverError, SpecError)
