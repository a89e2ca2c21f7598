"""nmpnn-design: design and verification of adaptive neural-network output
feedback controllers for uncertain non-minimum-phase nonlinear systems.

Implements, checks and goes beyond the method of "Adaptive stabilization of
non-minimum phase nonlinear systems using neural networks".  ``import
nmpnn_design as nd`` gives the whole public API (:data:`__all__`)::

    >>> import nmpnn_design as nd
    >>> d = nd.Design(nd.load_example("paper_repaired"))
    >>> d.report["section42.kyp"].holds          # every claim, with verdict, method, reason, witness
    True
    >>> nd.verify_certificate(d.certificate()).passed
    True

The names are imported on first use (PEP 562), so that ``nmpnn-design --help`` does not load
cvxpy or matplotlib.
"""

from importlib import import_module

from .core.errors import (
    AssumptionError,
    CertificateError,
    InputError,
    ModelValidityError,
    NmpnnError,
    SimulationError,
    SolverError,
    SpecError,
)
from .core.version import __version__

#: Public name -> the module that defines it.
_API = {
    # specs and examples
    "load_spec": "model.spec", "spec_with": "model.spec", "DesignSpec": "model.spec", "LAWS": "model.spec", "FEEDTHROUGH_MODES": "model.spec",
    "load_example": "model.examples", "EXAMPLES": "model.examples",
    # the plant and its sets
    "NormalFormPlant": "model.plant", "NormalFormSymbols": "model.plant", "Box": "core.sets",
    "check_model_validity": "model.validity", "ModelValidity": "model.validity",
    # the session, the main job, claims and certificates
    "Design": "design", "DesignReport": "design", "run_main_job": "pipeline",
    "REGISTRY": "claims.registry", "Claim": "claims.registry",
    "load_certificate": "claims.certificate", "write_certificate": "claims.certificate",
    "verify_certificate": "claims.verify",
    # the analyses, one per section of the paper
    "check_contraction": "model.contraction", "design_internal": "section3.reference",
    "error_dynamics": "error_dynamics.linear", "error_dynamics_from_spec": "error_dynamics.linear",
    "spr_test": "error_dynamics.spr.decision", "kyp_certificate": "error_dynamics.spr.kyp", "synthesize_spr": "error_dynamics.spr.synthesis",
    "passivity_indices": "error_dynamics.passivity", "plot_passivity": "error_dynamics.passivity",
    "statespace_tf": "error_dynamics.transfer", "closed_loop_nlsys": "closed_loop.interop", "nlsys_response": "closed_loop.interop",
    "check_small_gain": "closed_loop.smallgain", "prove": "proofs.prover", "replay_proof": "proofs.cover",
    # controller, simulation, export, plots
    "build_controller": "controller.build", "export_controller": "controller.export",
    "Simulator": "closed_loop.simulate", "SimulationOptions": "closed_loop.options",
    "local_stability_of_design": "closed_loop.local_stability", "LocalStability": "closed_loop.local_stability",
    "sweep": "closed_loop.basins", "grid_initial_conditions": "closed_loop.basins",
    "long_run_behaviour": "closed_loop.long_run", "along_phi": "closed_loop.manifold",
    # the search for a certified design
    "tune": "tuning", "TuneResult": "tuning",
    "plot_fig2": "closed_loop.plots", "plot_basins": "closed_loop.plots", "plot_manifold": "closed_loop.plots", "plot_run": "closed_loop.plots", "Plot": "core.figure",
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
