"""nmpnn-design: design and verification of adaptive neural-network output
feedback controllers for uncertain non-minimum-phase nonlinear systems.

Implements, checks and goes beyond the method of "Adaptive stabilization of
non-minimum phase nonlinear systems using neural networks".  ``import
nmpnn_design as nd`` gives the whole public API (:data:`__all__`)::

    >>> import nmpnn_design as nd
    >>> d = nd.Design(nd.load_example("paper_repaired"))
    >>> d.report                       # every claim, with verdict, method, reason, witness
    >>> nd.verify_certificate(d.certificate()).passed
    True

The names are imported on first use (PEP 562), so that ``nmpnn-design --help`` does not load
cvxpy or matplotlib.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("nmpnn-design")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+local"

from .errors import (AssumptionError, CertificateError, InputError, ModelValidityError, NmpnnError,
                     SimulationError, SolverError, SpecError)

#: Public name -> the module that defines it.
_API = {
    # specs and examples
    "load_spec": "spec", "DesignSpec": "spec", "LAWS": "spec", "FEEDTHROUGH_MODES": "spec",
    "load_example": "examples", "EXAMPLES": "examples",
    # the plant and its sets
    "NormalFormPlant": "plant", "NormalFormSymbols": "plant", "Box": "sets",
    "check_model_validity": "validity", "ModelValidity": "validity",
    # the session, the main job, claims and certificates
    "Design": "design", "DesignReport": "design", "run_main_job": "pipeline",
    "REGISTRY": "claims", "Claim": "claims",
    "load_certificate": "certificate", "write_certificate": "certificate",
    "verify_certificate": "verify",
    # the analyses, one per section of the paper
    "check_contraction": "contraction", "design_internal": "internal",
    "error_dynamics": "linear", "error_dynamics_from_spec": "linear",
    "spr_test": "spr", "kyp_certificate": "spr", "synthesize_spr": "spr",
    "passivity_indices": "passivity", "plot_passivity": "passivity",
    "statespace_tf": "linear", "closed_loop_nlsys": "interop", "nlsys_response": "interop",
    "check_small_gain": "smallgain", "prove": "interval", "replay_proof": "interval",
    # controller, simulation, export, plots
    "build_controller": "controller", "export_controller": "export",
    "Simulator": "simulate", "SimulationOptions": "simulate",
    "local_stability_of_design": "local_stability", "LocalStability": "local_stability",
    "sweep": "basins", "grid_initial_conditions": "basins",
    # the search for a certified design
    "tune": "tuning", "TuneResult": "tuning",
    "plot_fig2": "plots", "plot_basins": "plots", "plot_run": "plots", "Plot": "figure",
}

__all__ = sorted(_API) + ["AssumptionError", "CertificateError", "InputError", "ModelValidityError",
                          "NmpnnError", "SimulationError", "SolverError", "SpecError", "__version__"]


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'nmpnn_design' has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
