"""Design specs: TOML files (or dicts) describing a plant and the paper's design choices.

Spec content is data.  Expression strings are parsed by the whitelist parser
of :mod:`nmpnn_design.model.expressions`; nothing is evaluated.  Unknown keys are
rejected (a typo must not silently fall back to a default).  The format is
documented in the README; ``nmpnn_design/model/examples/paper.toml`` is the full
example.

Sections
--------
``[plant]``
    ``relative_degree`` r; ``b`` (string in z1..zr, η.., u); either
    ``f_eta`` (string or list of strings in z1, η..) or ``F``, ``g`` and
    ``delta_eta``.  ``internal_dimension`` is optional (inferred).
``[sets]``
    ``[lower, upper]`` for every z_i, every η_j and ``u`` (all required:
    Assumption 2 needs a bounded u-range), lower < upper; the z_i and η_j
    ranges contain 0 in their interior.

After the sets and the model are built, every model expression and its first
derivatives are proved finite on the operating set (:mod:`nmpnn_design.model.validity`,
``docs/model-validity.md``) before any design step; the result is ``spec.validity``.
``[model]``
    ``bhat`` = b̂(y, u) of eq. (15) (symbols ``y``, ``u``); optional
    ``bhat_inverse`` = u = b̂⁻¹(y, v) in closed form (symbols ``y``, ``v``).
``[internal]``
    Section 3: ``k`` (list, or ``"lqr"`` / ``"place"``), ``poles`` (for
    ``"place"``), ``Q1`` (matrix, optional), ``k_c`` (number or ``"auto"``).
``[error_dynamics]``
    Section 4.2: ``N_L``, ``D_L``, ``N_ad``, ``D_ad``, ``T`` as coefficient lists,
    highest power first; finite, non-zero magnitudes in [1/MAX_MAGNITUDE, MAX_MAGNITUDE]
    (:data:`nmpnn_design.core.validate.MAX_MAGNITUDE`, also the bound of ``internal.k_c``).
``[nn]``
    Section 4.3: ``hidden`` (m), ``activation``, ``n1``, ``Td``, ``gamma_w``,
    ``gamma_v``, ``gamma_phi``, ``epsilon`` (tanh smoothing; 0 means sgn),
    ``init_scale``, ``seed``, ``phi0``, ``feedthrough`` (``"delayed"`` or
    ``"implicit"``), ``yd_derivative`` (``"none"`` or ``"model"``); beyond the paper, ``robust``
    (``"none"``, ``"sigma"``, ``"e-mod"``, ``"projection"``) with its constants ``sigma``, ``nu`` or
    ``bound_w``, ``bound_V``, ``bound_phi``, and ``dead_zone`` (any law;
    :class:`~nmpnn_design.controller.nn.RobustAdaptation`).
``[simulation]``
    ``t_final``, ``law`` (``"L"``, ``"L+ad"``, ``"L+ad-R"`` or ``"all"``),
    ``[simulation.x0]`` initial plant state by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Optional, Union

import casadi as ca
import numpy as np
import tomllib

from ..core.errors import SpecError
from ..core.sets import Box
from ..core.validate import MAX_DEGREE, MAX_MAGNITUDE, bounded_coefficients
from ..core.verdict import Brief
from .expressions import parse_expression
from .plant import NormalFormPlant, NormalFormSymbols, state_symbol_names
from .validity import ModelValidity, require_model_validity

__all__ = ["LAWS", "FEEDTHROUGH_MODES", "YD_DERIVATIVE_MODES", "ACTIVATIONS", "ROBUST_LAWS", "ROBUST_CONSTANTS", "OperatingSets",
           "ModelSpec", "InternalSpec", "ErrorDynamicsSpec", "NNSpec", "SimulationSpec",
           "DesignSpec", "load_spec", "spec_with"]

LAWS = ("L", "L+ad", "L+ad-R")
FEEDTHROUGH_MODES = ("delayed", "implicit")
YD_DERIVATIVE_MODES = ("none", "model")
ACTIVATIONS = ("tanh",)
#: The adaptive laws: the paper's (47) and the robust modifications beyond it
#: (:class:`~nmpnn_design.controller.nn.RobustAdaptation`).
ROBUST_LAWS = ("none", "sigma", "e-mod", "projection")
#: The constant each robust law needs (positive), and the ones no law but it may set.
ROBUST_CONSTANTS = {"sigma": ("sigma",), "e-mod": ("nu",), "projection": ("bound_w", "bound_V", "bound_phi"),
                    "none": ()}

#: The sections of a spec, in the order of the README, the examples and :func:`spec_to_toml`.
_SECTION_ORDER = ("plant", "sets", "model", "internal", "error_dynamics", "nn", "simulation")
_SECTIONS = {"name", "description", *_SECTION_ORDER}
#: Longest text of a spec (its name, description, an expression): a spec is data a certificate carries, a reader
#: may be shown it, and nothing longer is a plant's.
MAX_TEXT = 2000


@dataclass(frozen=True, kw_only=True)
class OperatingSets:
    """Compact sets Ω_z, Ω_η and the u-range (Assumption 2, erratum 5)."""

    z: Box
    eta: Box
    u: Box

    @property
    def full(self) -> Box:
        """z × η × u, axes ``z1..zr, eta.., u``."""
        return self.z.product(self.eta).product(self.u)

    def to_dict(self) -> dict:
        return self.full.to_dict()


@dataclass(frozen=True, kw_only=True)
class ModelSpec:
    """b̂(y, u) of eq. (15) and, optionally, its closed-form inverse in v.

    Attributes
    ----------
    y, v : casadi.SX
        Symbols of the measured output and of the pseudo control.
    bhat_yu : casadi.SX
        b̂ in the symbols ``y`` and the plant's ``u``.
    bhat : casadi.SX
        b̂ with y replaced by the plant's z1 (for Assumption 3).
    bhat_inverse_yv : casadi.SX or None
        u = b̂⁻¹(y, v) in ``y`` and ``v``.
    bhat_inverse : casadi.SX or None
        The same in z1 and v.
    """

    y: Any
    v: Any
    bhat_yu: Any
    bhat: Any
    bhat_inverse_yv: Any = None
    bhat_inverse: Any = None
    text: dict = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class InternalSpec:
    """Section 3 design choices (eq. 5, 7, 9, 13)."""

    k: Union[list, str] = "lqr"
    poles: Optional[list] = None
    Q1: Optional[list] = None
    k_c: Union[float, str] = "auto"


@dataclass(frozen=True, kw_only=True)
class ErrorDynamicsSpec:
    """Section 4.2 polynomials (highest power first): eqs. (24), (25), (29)."""

    N_L: list
    D_L: list
    N_ad: list
    D_ad: list
    T: list


@dataclass(frozen=True, kw_only=True)
class NNSpec:
    """Section 4.3 choices: MLP (37), delay line (35), adaptation (47), robust term (40)."""

    hidden: int = 20
    activation: str = "tanh"
    n1: int = 4
    Td: float = 0.01
    gamma_w: float = 0.1
    gamma_v: float = 0.1
    gamma_phi: float = 0.1
    epsilon: float = 0.9
    init_scale: float = 0.01
    seed: int = 0
    phi0: float = 0.0
    feedthrough: str = "delayed"
    yd_derivative: str = "none"
    robust: str = "none"
    sigma: float = 0.0
    nu: float = 0.0
    bound_w: float = 0.0
    bound_V: float = 0.0
    bound_phi: float = 0.0
    dead_zone: float = 0.0


@dataclass(frozen=True, kw_only=True)
class SimulationSpec:
    """Closed-loop simulation choices (the paper gives neither x0 nor the horizon)."""

    t_final: float = 20.0
    law: str = "all"
    x0: dict = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True, repr=False)
class DesignSpec(Brief):
    """A parsed spec: the plant, the sets and every design choice of the paper (docs: the README's spec section).

    Attributes
    ----------
    name, description : str
        The spec's own words (at most :data:`MAX_TEXT` characters each).
    plant : NormalFormPlant
        ``[plant]``: eq. (1).
    sets : OperatingSets
        ``[sets]``: the compact operating boxes of z, η and u.
    model : ModelSpec
        ``[model]``: b̂(y, u) of (15) and its inverse.
    internal : InternalSpec
        ``[internal]``: k, Q1, k_c of Section 3.
    error_dynamics : ErrorDynamicsSpec
        ``[error_dynamics]``: L, G_ad, T of Section 4.2.
    nn : NNSpec
        ``[nn]``: the MLP, its delay line and adaptation gains.
    simulation : SimulationSpec
        ``[simulation]``: x0, horizon, law.
    raw : dict
        The spec as read (TOML-equivalent), what a certificate stores.
    validity : ModelValidity
        Every model expression and its first derivatives finite on the operating set
        (:func:`~nmpnn_design.model.validity.check_model_validity`, proved before any design step).
    source : str, optional
        The file it was read from.
    """

    name: str
    description: str
    plant: NormalFormPlant
    sets: OperatingSets
    model: ModelSpec
    internal: InternalSpec
    error_dynamics: ErrorDynamicsSpec
    nn: NNSpec
    simulation: SimulationSpec
    raw: dict
    validity: ModelValidity
    source: Optional[str] = None

    def _headline(self) -> str:
        p = self.plant
        return (f"{self.name!r}: r = {p.r}, dim η = {p.n_eta}, law {self.simulation.law}, "
                f"{self.nn.feedthrough} feedthrough" + (f", from {self.source}" if self.source else ""))

    @property
    def linear(self) -> ErrorDynamicsSpec:
        """Alias of :attr:`error_dynamics`."""
        return self.error_dynamics


def load_spec(source: Union[str, Path, Mapping]) -> DesignSpec:
    """Read a spec from a TOML file path, a TOML string or an already parsed dict.

    Parameters
    ----------
    source : str, Path or mapping
        A path to a TOML file, TOML text, or the dict ``tomllib`` reads from one (never evaluated: a whitelist
        parser reads every expression).

    Raises
    ------
    SpecError
        Unreadable TOML, unknown or missing keys, wrong types, malformed
        expressions (with the position inside the string), degenerate sets; a
        :class:`~nmpnn_design.core.errors.ModelValidityError` when a model expression or
        a first derivative is not finite somewhere on the operating set (the
        parameter is the expression key, the witness point is in the message).
    """
    path = None
    if isinstance(source, Mapping):
        raw = _plain(source)
    elif isinstance(source, (str, Path)):
        text, path = _read_text(source)
        try:
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SpecError(f"not valid TOML: {exc}", "spec") from None
    else:
        raise SpecError(f"expected a path, a TOML string or a dict, got {type(source).__name__}", "spec")
    return _build(raw, path)


def spec_with(spec: DesignSpec, *, k_c: Union[float, str, None] = None, Td: Optional[float] = None,
              feedthrough: Optional[str] = None) -> DesignSpec:
    """A copy of ``spec`` with ``internal.k_c``, ``nn.Td`` or ``nn.feedthrough`` replaced (re-parsed from
    ``spec.raw``, so every check of :func:`load_spec` applies): the paper's printed gains against corrected ones,
    Td studies.  ``k_c="auto"`` selects the corrected design of eq. (13) (erratum 2).

    Parameters
    ----------
    spec : DesignSpec
    k_c : float or "auto", optional
    Td : float, optional
    feedthrough : {"delayed", "implicit"}, optional
    """
    raw = {key: (dict(value) if isinstance(value, dict) else value) for key, value in spec.raw.items()}
    if k_c is not None:
        raw.setdefault("internal", {})["k_c"] = k_c if isinstance(k_c, str) else float(k_c)
    if Td is not None:
        raw.setdefault("nn", {})["Td"] = float(Td)
    if feedthrough is not None:
        raw.setdefault("nn", {})["feedthrough"] = str(feedthrough)
    return load_spec(raw)


def _read_text(source) -> tuple:
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source and
                                    source.endswith(".toml")):
        p = Path(source)
        try:
            return p.read_text(encoding="utf-8"), str(p)
        except OSError as exc:
            raise SpecError(f"cannot read {p}: {exc.strerror}", "spec") from None
        except UnicodeDecodeError as exc:
            raise SpecError(f"cannot read {p}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} "
                            f"at offset {exc.start}); a spec is a UTF-8 TOML file", "spec") from None
    return str(source), None


def _plain(obj):
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _build(raw: dict, path: Optional[str]) -> DesignSpec:
    _reject_unknown(raw, _SECTIONS, "")
    for section in ("plant", "sets", "model", "error_dynamics"):
        if section not in raw:
            raise SpecError(f"missing section [{section}]", section)
    plant = _build_plant(_section(raw, "plant"))
    sets = _build_sets(_section(raw, "sets"), plant)
    model = _build_model(_section(raw, "model"), plant)
    validity = require_model_validity(plant, sets, model)
    internal = _build_internal(_section(raw, "internal", optional=True), plant)
    error_dynamics = _build_error_dynamics(_section(raw, "error_dynamics"))
    nn = _build_nn(_section(raw, "nn", optional=True), plant)
    simulation = _build_simulation(_section(raw, "simulation", optional=True), plant)
    return DesignSpec(name=_string(raw.get("name", "design"), "name"),
                      description=_string(raw.get("description", ""), "description"),
                      plant=plant, sets=sets, model=model, internal=internal,
                      error_dynamics=error_dynamics, nn=nn, simulation=simulation, raw=raw,
                      validity=validity, source=path)


# -- sections ------------------------------------------------------------------------
def _build_plant(sec: dict) -> NormalFormPlant:
    _reject_unknown(sec, {"relative_degree", "internal_dimension", "b", "f_eta", "F", "g",
                          "delta_eta"}, "plant")
    r = _positive_int(_required(sec, "relative_degree", "plant"), "plant.relative_degree", maximum=MAX_DEGREE)
    has_fe = "f_eta" in sec
    has_lin = [key for key in ("F", "g", "delta_eta") if key in sec]
    if has_fe and has_lin:
        raise SpecError(f"give either f_eta or F, g and delta_eta, not both (found f_eta and "
                        f"{', '.join(has_lin)})", "plant")
    if not has_fe and len(has_lin) != 3:
        raise SpecError("give f_eta, or all of F, g and delta_eta", "plant")
    dyn = sec["f_eta"] if has_fe else sec["delta_eta"]
    dyn_key = "plant.f_eta" if has_fe else "plant.delta_eta"
    dyn_list = [dyn] if isinstance(dyn, str) else dyn
    if not isinstance(dyn_list, list) or not dyn_list:
        raise SpecError("must be a string or a non-empty list of strings", dyn_key)
    n_eta = len(dyn_list)
    if "internal_dimension" in sec:
        declared = _positive_int(sec["internal_dimension"], "plant.internal_dimension")
        if declared != n_eta:
            raise SpecError(f"declares {declared} internal states but {dyn_key} has {n_eta} entries",
                            "plant.internal_dimension")
    symbols = NormalFormSymbols(r, n_eta)
    names = symbols.by_name()
    z_names, eta_names = state_symbol_names(r, n_eta)
    internal_names = {n: names[n] for n in ("z1",) + eta_names}
    b = parse_expression(_string(_required(sec, "b", "plant"), "plant.b"),
                         names, "plant.b")
    dyn_sx = [parse_expression(_string(text, f"{dyn_key}[{i}]"), internal_names, f"{dyn_key}[{i}]")
              for i, text in enumerate(dyn_list)]
    texts = {"b": sec["b"], dyn_key.split(".")[1]: dyn_list}
    if has_fe:
        return NormalFormPlant.from_internal_dynamics(symbols, b, ca.vertcat(*dyn_sx), expressions=texts)
    F = _matrix(sec["F"], (n_eta, n_eta), "plant.F")
    g = _matrix(sec["g"], (n_eta,), "plant.g")
    texts.update(F=F.tolist(), g=g.tolist())
    return NormalFormPlant.from_linear_part(symbols, b, F, g, ca.vertcat(*dyn_sx), expressions=texts)


def _build_sets(sec: dict, plant: NormalFormPlant) -> OperatingSets:
    z_names, eta_names = state_symbol_names(plant.r, plant.n_eta)
    expected = set(z_names) | set(eta_names) | {"u"}
    _reject_unknown(sec, expected, "sets")
    for name in z_names + eta_names + ("u",):
        if name not in sec:
            extra = " (Assumption 2 needs a bounded u-range: u ∈ R cannot be checked)" if name == "u" else ""
            raise SpecError(f"missing range for {name}{extra}", f"sets.{name}")
    ranges = {}
    for name in z_names + eta_names + ("u",):
        lo, hi = _range(sec[name], f"sets.{name}", around_origin=(name != "u"))
        ranges[name] = (lo, hi)
    box = Box.from_ranges(ranges)
    return OperatingSets(z=box.select(z_names), eta=box.select(eta_names), u=box.select(("u",)))


def _build_model(sec: dict, plant: NormalFormPlant) -> ModelSpec:
    _reject_unknown(sec, {"bhat", "bhat_inverse"}, "model")
    y, v = ca.SX.sym("y"), ca.SX.sym("v")
    text = {"bhat": _string(_required(sec, "bhat", "model"), "model.bhat")}
    bhat_yu = parse_expression(text["bhat"], {"y": y, "u": plant.u}, "model.bhat")
    z1 = plant.z[0]
    bhat = ca.substitute(bhat_yu, y, z1)
    inv_yv = inv = None
    if "bhat_inverse" in sec:
        text["bhat_inverse"] = _string(sec["bhat_inverse"], "model.bhat_inverse")
        inv_yv = parse_expression(text["bhat_inverse"], {"y": y, "v": v}, "model.bhat_inverse")
        inv = ca.substitute(inv_yv, y, z1)
        _check_inverse(bhat_yu, inv_yv, y, plant.u, v)
    return ModelSpec(y=y, v=v, bhat_yu=bhat_yu, bhat=bhat, bhat_inverse_yv=inv_yv,
                     bhat_inverse=inv, text=text)


def _check_inverse(bhat_yu, inv_yv, y, u, v, n: int = 64):
    """b̂(y, b̂⁻¹(y, v)) = v at random points: a wrong closed-form inverse is a spec error."""
    fn = ca.Function("roundtrip", [y, v], [ca.substitute(bhat_yu, u, inv_yv)])
    rng = np.random.default_rng(0)
    pts = rng.uniform(-2.0, 2.0, size=(n, 2))
    got = np.array(fn.map(n)(pts[:, 0], pts[:, 1])).ravel()
    ok = np.isfinite(got)
    err = np.abs(got[ok] - pts[ok, 1])
    if ok.any() and np.max(err) > 1e-8 * (1 + np.max(np.abs(pts[:, 1]))):
        i = int(np.argmax(err))
        raise SpecError(f"bhat_inverse is not the inverse of bhat in u: b̂(y, b̂⁻¹(y, v)) − v = "
                        f"{err[i]:.3g} at (y, v) = ({pts[ok][i, 0]:.3g}, {pts[ok][i, 1]:.3g})",
                        "model.bhat_inverse")


def _build_internal(sec: dict, plant: NormalFormPlant) -> InternalSpec:
    _reject_unknown(sec, {"k", "poles", "Q1", "k_c"}, "internal")
    n = plant.n_eta
    k = sec.get("k", "lqr")
    if isinstance(k, str):
        if k not in ("lqr", "place"):
            raise SpecError(f"must be a list of {n} numbers, 'lqr' or 'place', got {k!r}", "internal.k")
    else:
        k = _matrix(k, (n,), "internal.k").tolist()
    poles = sec.get("poles")
    if poles is not None:
        poles = _matrix(poles, (n,), "internal.poles").tolist()
        if any(p >= 0 for p in poles):
            raise SpecError(f"poles must have negative real parts, got {poles}", "internal.poles")
    if k == "place" and poles is None:
        raise SpecError("k = 'place' needs internal.poles", "internal.poles")
    Q1 = sec.get("Q1")
    if Q1 is not None:
        Q1 = _matrix(Q1, (n, n), "internal.Q1").tolist()
    k_c = sec.get("k_c", "auto")
    if isinstance(k_c, str):
        if k_c != "auto":
            raise SpecError(f"must be a number or 'auto', got {k_c!r}", "internal.k_c")
    else:
        k_c = _number(k_c, "internal.k_c")
        if abs(k_c) > MAX_MAGNITUDE:
            raise SpecError(f"must have magnitude at most {MAX_MAGNITUDE:g}, got {k_c:g}", "internal.k_c")
    return InternalSpec(k=k, poles=poles, Q1=Q1, k_c=k_c)


def _build_error_dynamics(sec: dict) -> ErrorDynamicsSpec:
    keys = ("N_L", "D_L", "N_ad", "D_ad", "T")
    _reject_unknown(sec, set(keys), "error_dynamics")
    polys = {}
    for key in keys:
        where = f"error_dynamics.{key}"
        coeffs = _matrix(_required(sec, key, "error_dynamics"), None, where)
        if coeffs.size == 0 or not np.any(coeffs != 0):
            raise SpecError("must be a non-zero coefficient list (highest power first)", where)
        polys[key] = bounded_coefficients(coeffs.tolist(), where, error=SpecError)
    return ErrorDynamicsSpec(**polys)


def _build_nn(sec: dict, plant: NormalFormPlant) -> NNSpec:
    defaults = NNSpec()
    _reject_unknown(sec, set(defaults.__dataclass_fields__), "nn")
    values = {}
    for key, default in defaults.__dataclass_fields__.items():
        value = sec.get(key, default.default)
        where = f"nn.{key}"
        if key in ("hidden", "n1", "seed"):
            value = _positive_int(value, where, allow_zero=(key == "seed"))
        elif key in ("activation", "feedthrough", "yd_derivative", "robust"):
            allowed = {"activation": ACTIVATIONS, "feedthrough": FEEDTHROUGH_MODES,
                       "yd_derivative": YD_DERIVATIVE_MODES, "robust": ROBUST_LAWS}[key]
            value = _string(value, where)
            if value not in allowed:
                raise SpecError(f"must be one of {allowed}, got {value!r}", where)
        else:
            value = _number(value, where)
            if key in ("Td", "gamma_w", "gamma_v", "gamma_phi") and value <= 0:
                raise SpecError(f"must be positive, got {value}", where)
            if key in ("epsilon", "init_scale", "phi0", "sigma", "nu", "bound_w", "bound_V", "bound_phi",
                       "dead_zone") and value < 0:
                raise SpecError(f"must be non-negative, got {value}", where)
        values[key] = value
    _check_robust(values)
    if values["n1"] < plant.r + 1:
        raise SpecError(f"n1 = {values['n1']} must be at least r + 1 = {plant.r + 1} so that the "
                        "delay line holds at least one input (eq. 35)", "nn.n1")
    return NNSpec(**values)


def _check_robust(values: dict):
    """The robust law's constants: each it needs positive, none of another law's set (a constant that would be
    silently ignored is an error)."""
    law = values["robust"]
    for name in ROBUST_CONSTANTS[law]:
        if not values[name] > 0:
            raise SpecError(f"must be positive with robust = {law!r}, got {values[name]}", f"nn.{name}")
    for other, names in ROBUST_CONSTANTS.items():
        for name in names:
            if other != law and values[name] != 0:
                raise SpecError(f"is a constant of robust = {other!r}, but robust = {law!r}", f"nn.{name}")


def _build_simulation(sec: dict, plant: NormalFormPlant) -> SimulationSpec:
    _reject_unknown(sec, {"t_final", "law", "x0"}, "simulation")
    t_final = _number(sec.get("t_final", 20.0), "simulation.t_final")
    if t_final <= 0:
        raise SpecError(f"must be positive, got {t_final}", "simulation.t_final")
    law = _string(sec.get("law", "all"), "simulation.law")
    if law not in LAWS + ("all",):
        raise SpecError(f"must be one of {LAWS + ('all',)}, got {law!r}", "simulation.law")
    x0_raw = sec.get("x0", {})
    if not isinstance(x0_raw, dict):
        raise SpecError("must be a table of initial values by state name", "simulation.x0")
    _reject_unknown(x0_raw, set(plant.state_names), "simulation.x0")
    x0 = {name: _number(x0_raw.get(name, 0.0), f"simulation.x0.{name}") for name in plant.state_names}
    return SimulationSpec(t_final=t_final, law=law, x0=x0)


# -- primitive validators -------------------------------------------------------------------
def _section(raw: dict, name: str, optional: bool = False) -> dict:
    sec = raw.get(name, {} if optional else None)
    if not isinstance(sec, dict):
        raise SpecError(f"[{name}] must be a table", name)
    return sec


def _reject_unknown(sec: dict, allowed: set, where: str):
    for key in sec:
        if key not in allowed:
            prefix = f"{where}." if where else ""
            raise SpecError(f"unknown key {key!r} (allowed: {', '.join(sorted(allowed))})",
                            f"{prefix}{key}")


def _required(sec: dict, key: str, where: str):
    if key not in sec:
        raise SpecError("missing", f"{where}.{key}")
    return sec[key]


def _string(value, where: str) -> str:
    if not isinstance(value, str):
        raise SpecError(f"must be a string, got {type(value).__name__}", where)
    if len(value) > MAX_TEXT:
        raise SpecError(f"has {len(value)} characters, more than {MAX_TEXT}", where)
    return value


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"must be a number, got {value!r}", where)
    value = float(value)
    if not math.isfinite(value):
        raise SpecError(f"must be finite, got {value}", where)
    return value


def _positive_int(value, where: str, allow_zero: bool = False, maximum: Optional[int] = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < (0 if allow_zero else 1):
        kind = "non-negative" if allow_zero else "positive"
        raise SpecError(f"must be a {kind} integer, got {value!r:.40}", where)
    if maximum is not None and value > maximum:
        raise SpecError(f"must be at most {maximum}, got {value!r:.40}", where)
    return int(value)


def _range(value, where: str, around_origin: bool) -> tuple:
    """``[lower, upper]`` with lower < upper (a degenerate set is rejected: every claim is
    about a neighbourhood, and the sign of ∂b/∂u or (23) needs a u-range); with
    ``around_origin`` (the sets Ω_z, Ω_η of eq. (1)) 0 must lie in the interior, since the
    equilibrium the controller stabilises is the origin."""
    if not isinstance(value, list) or len(value) != 2:
        raise SpecError(f"must be [lower, upper], got {value!r}", where)
    lo, hi = (_number(v, where) for v in value)
    if lo > hi:
        raise SpecError(f"lower bound {lo} exceeds upper bound {hi}", where)
    if lo == hi:
        raise SpecError(f"the range [{lo}, {hi}] has zero width: every set must have lower < "
                        "upper, the claims are about neighbourhoods (Assumption 2 and (23) need "
                        "a u-range)", where)
    if around_origin and not lo < 0.0 < hi:
        raise SpecError(f"the range [{lo}, {hi}] must contain 0 in its interior: the operating "
                        "sets Ω_z, Ω_η are neighbourhoods of the equilibrium z = 0, η = 0", where)
    return lo, hi


def _matrix(value, shape, where: str) -> np.ndarray:
    def flat(v):
        if isinstance(v, list):
            return [flat(e) for e in v]
        return _number(v, where)
    if not isinstance(value, list):
        raise SpecError(f"must be a list of numbers, got {value!r}", where)
    entries = flat(value)                    # SpecError (naming ``where``) on a non-finite entry
    try:
        arr = np.array(entries, dtype=float)
    except ValueError:
        raise SpecError("rows must have equal lengths", where) from None
    if shape is None:
        if arr.ndim != 1:
            raise SpecError(f"must be a flat list of numbers, got shape {arr.shape}", where)
        return arr
    if arr.size != int(np.prod(shape)):
        raise SpecError(f"must have shape {shape}, got {arr.shape}", where)
    return arr.reshape(shape)


# -- writing ---------------------------------------------------------------------------------
def spec_to_toml(raw: Mapping, *, header: tuple = (), comments: Optional[Mapping] = None) -> str:
    """A spec's raw dict (:attr:`DesignSpec.raw`) as TOML text that :func:`load_spec` reads back to the
    same dict.

    Parameters
    ----------
    raw : mapping
        Top-level strings (``name``, ``description``) and the sections; nested tables
        (``[simulation.x0]``) are written as sub-tables.
    header : sequence of str
        Comment lines written first (without the ``#``).
    comments : mapping, optional
        ``{"section.key": text}``: a comment written at the end of that key's line.

    Floats are written with ``repr`` (they read back bit for bit); strings as TOML basic strings.
    """
    comments = dict(comments or {})
    lines = [f"# {line}".rstrip() for line in header]

    def emit(table: Mapping, path: str):
        subtables = []
        for key, value in table.items():
            if isinstance(value, Mapping):
                subtables.append((key, value))
                continue
            where = f"{path}.{key}" if path else key
            note = comments.get(where)
            lines.append(f"{_toml_key(key)} = {_toml_value(value, where)}" + (f"   # {note}" if note else ""))
        for key, value in subtables:
            name = f"{path}.{key}" if path else key
            lines.extend(["", f"[{name}]"])
            emit(value, name)

    top = {k: v for k, v in raw.items() if not isinstance(v, Mapping)}
    emit(top, "")
    order = [s for s in _SECTION_ORDER if s in raw] + [s for s in raw if isinstance(raw[s], Mapping)
                                                       and s not in _SECTION_ORDER]
    for section in order:
        lines.extend(["", f"[{section}]"])
        emit(raw[section], section)
    return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    return key if key and all(c.isalnum() and c.isascii() or c in "_-" for c in key) else _toml_string(key)


def _toml_string(text: str) -> str:
    import json

    return json.dumps(text, ensure_ascii=False)     # JSON's escapes are valid TOML basic-string escapes


def _toml_value(value, where: str) -> str:
    if isinstance(value, np.generic):          # numpy scalars: written as the Python number they hold
        value = value.item()
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SpecError(f"cannot write the non-finite number {value}", where)
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    raise SpecError(f"cannot write a {type(value).__name__} in a spec", where)
