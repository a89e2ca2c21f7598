"""Regenerate the parts of the docs derived from the claims registry and from the library's certificates.

    python docs/regenerate.py                 # write the schema, the claims table and the library table
    python docs/regenerate.py --check         # exit 1 if any of them is out of date (the tests do this)
    python docs/regenerate.py --certificates  # first recompute every committed certificate (slow): the library's,
                                              # the paper's two (as the notebooks write them) and the tuned
                                              # specs' (from docs/tuned/<name>.toml, without re-running tune)
    python docs/regenerate.py --tuned [NAME ...]   # first re-run `tune` on every (or the named) example (slow)
    python docs/regenerate.py --figures            # first redraw docs/figures/manifold_paper_repaired.png and
                                                   # docs/figures/basins_by_rate_paper_repaired.png

The verdict table of ``docs/plant-library.md`` is derived from the committed certificates in
``certificates/library/`` (one per plant of the library, re-verified by the test suite), so checking it
needs no design.  Likewise the table of ``docs/tune.md`` is derived from the committed records of
``docs/tuned/<name>.tune.json`` written by ``--tuned`` (with the tuned specs ``docs/tuned/<name>.toml``
and their certificates ``certificates/tuned/<name>.json``, re-verified by the test suite).
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from nmpnn_design.claims.certificate import certificate_schema
from nmpnn_design.claims.registry import claims_table

DOCS = Path(__file__).resolve().parent
SCHEMA_FILE = DOCS / "certificate.schema.json"
TABLE_FILE = DOCS / "certificate.md"
LIBRARY_FILE = DOCS / "plant-library.md"
LIBRARY_CERTIFICATES = DOCS.parent / "certificates" / "library"
TUNE_FILE = DOCS / "tune.md"
TUNED = DOCS / "tuned"
TUNED_CERTIFICATES = DOCS.parent / "certificates" / "tuned"
#: The committed tuned records: 64 evaluations each, deterministic (no wall-clock budget: `time=None`).
TUNE_SETTINGS = {"budget": 64, "seed": 0, "time": None}
#: The paper's own three readings are not part of the library table (their certificates are the notebooks').
PAPER_EXAMPLES = ("paper", "paper_affine", "paper_repaired")
#: Examples whose before/after figure is committed (docs/figures/tuned_<name>.png).
TUNED_FIGURES = PAPER_EXAMPLES


def _block(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- {name}:start[^\n]*-->\n).*?(<!-- {name}:end -->)", re.S)


def library_names() -> tuple:
    from nmpnn_design.model.examples import EXAMPLES

    return tuple(n for n in EXAMPLES if n not in PAPER_EXAMPLES)


def _word(keys: dict, key: str) -> str:
    for word in ("holds", "fails", "undecided"):
        if key in keys[word]:
            return {"holds": "holds", "fails": "**fails**", "undecided": "undecided"}[word]
    raise KeyError(key)


def library_table() -> str:
    """The Markdown verdict table of every library plant, from its committed certificate."""
    from nmpnn_design.model.examples import example_summaries

    summaries = {s.name: s for s in example_summaries()}
    rows = ["| plant | r | dim η | affine | (a) hypotheses | (b) Theorem 1 / 2 / 3 | (c) local stability at S*(φ0) | "
            "(c) runs from the certified region (evidence) | (c) closed-loop verdict | paper contradicted |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for name in library_names():
        path = LIBRARY_CERTIFICATES / f"{name}.json"
        if not path.exists():
            raise SystemExit(f"{path} is missing: run python docs/regenerate.py --certificates")
        cert = json.loads(path.read_text(encoding="utf-8"))
        c = cert["conclusion"]
        hyp = c["hypotheses"]
        n_hyp = sum(len(v) for v in hyp.values())
        hyp_text = f"{len(hyp['holds'])}/{n_hyp} hold" + "".join(
            f"; {word}: " + ", ".join(f"`{k}`" for k in hyp[word]) for word in ("fails", "undecided") if hyp[word])
        theorems = " / ".join(_word(c["paper_conclusions"], k) for k in
                              ("theorem1.isps", "theorem2.tracking", "theorem3.small_gain"))
        s = summaries[name]
        rows.append(f"| `{name}` | {s.r} | {s.n_eta} | {'yes' if s.affine else 'no'} | {hyp_text} | {theorems} | "
                    f"{_word(c['established'], 'closed_loop.local_stability')} | "
                    f"{_word(c['evidence'], 'closed_loop.long_runs')} ({_long_tally(cert)}) | "
                    f"{_word(c['established'], 'closed_loop.verdict')} | "
                    f"{'**yes**' if c['paper_contradicted'] else 'no'} |")
    return "\n".join(rows) + "\n"


def _long_tally(cert) -> str:
    """The runs' classes and events in a few words, from a certificate's stored fates and events."""
    from nmpnn_design.claims.certificate import decode
    from nmpnn_design.closed_loop.long_run import EVENTS, LONG_RUN_CLASSES, SENSITIVE, mask_classes

    numbers = decode(next(cl for cl in cert["claims"] if cl["key"] == "closed_loop.long_runs")["numbers"])
    if not numbers:
        return "not run"
    labels = [c[0] if len(c) == 1 else SENSITIVE for c in (mask_classes(int(m)) for m in numbers["fates"])]
    text = ", ".join(f"{labels.count(c)} {c}" for c in LONG_RUN_CLASSES + (SENSITIVE,) if labels.count(c)) + \
        f" of {len(labels)} over {numbers['t_final']:g} s"
    for bit, event in enumerate(EVENTS):
        count = sum(1 for m in numbers["events"] if int(m) >> bit & 1)
        if count:
            text += f"; {count} {event}{'s' if count > 1 else ''}"
    return text


#: The paper's certificates committed at the top of certificates/ (written by the notebooks paper_example.ipynb
#: and spr_design.ipynb from the built-in specs of these names).
PAPER_CERTIFICATES = ("paper", "paper_repaired")


def _write_verified(spec, path: Path):
    """Design ``spec`` (a name or a path), verify its fresh certificate and write it to ``path``."""
    import nmpnn_design as nd

    print(f"designing {spec} -> {path.relative_to(DOCS.parent)} ...", file=sys.stderr, flush=True)
    design = nd.Design(spec)
    report = nd.verify_certificate(json.loads(json.dumps(design.certificate())))
    if not report.passed:
        raise SystemExit(f"the fresh certificate of {spec} does not verify:\n{report.table()}")
    path.parent.mkdir(parents=True, exist_ok=True)
    design.write_certificate(path)


def write_certificates():
    """Every committed certificate from its spec: the library's, the paper's and the committed tuned specs'."""
    for name in library_names():
        _write_verified(name, LIBRARY_CERTIFICATES / f"{name}.json")
    for name in PAPER_CERTIFICATES:
        _write_verified(name, DOCS.parent / "certificates" / f"{name}.json")
    for toml in sorted(TUNED.glob("*.toml")):
        _write_verified(str(toml), TUNED_CERTIFICATES / f"{toml.stem}.json")


def write_tuned(names=()):
    """``tune`` every example: first with the operating box kept; when no candidate is feasible, again with
    ``allow_box`` (shrinking the z1 and η ranges).  Writes the tuned spec, its certificate and the record."""
    from nmpnn_design.claims.certificate import write_certificate
    from nmpnn_design.model.examples import EXAMPLES
    from nmpnn_design.tuning import tune

    TUNED.mkdir(exist_ok=True)
    TUNED_CERTIFICATES.mkdir(parents=True, exist_ok=True)
    for name in names or EXAMPLES:
        for allow_box in (False, True):
            print(f"tuning {name} (allow_box={allow_box}) ...", file=sys.stderr, flush=True)
            result = tune(name, allow_box=allow_box, progress=False, **TUNE_SETTINGS)
            print(result.summary(), file=sys.stderr, flush=True)
            if result.best is not None:
                break
        record = result.to_dict() | {"allow_box": allow_box}
        (TUNED / f"{name}.tune.json").write_text(json.dumps(record, indent=1, default=str) + "\n", encoding="utf-8")
        for stale in (TUNED / f"{name}.toml", TUNED_CERTIFICATES / f"{name}.json"):
            stale.unlink(missing_ok=True)
        if result.best is None:
            continue
        if not result.verified:
            raise SystemExit(f"the tuned certificate of {name} does not verify:\n{result.verification.table()}")
        result.write_spec(TUNED / f"{name}.toml")
        write_certificate(result.certificate, TUNED_CERTIFICATES / f"{name}.json")
        if name in TUNED_FIGURES:
            result.plot(DOCS / "figures" / f"tuned_{name}.png")


def _count(c: dict) -> str:
    return f"{c['converged']}/{c['grid']}" if c and c.get("grid") else "—"


def tuned_table() -> str:
    """The Markdown table of ``docs/tune.md``, from the committed records ``docs/tuned/<name>.tune.json``."""
    from nmpnn_design.model.examples import EXAMPLES
    from nmpnn_design.tuning import claim_kind

    rows = ["| spec | box searched | before: claims failing | before: L+ad−R converges (spec's box) | after: L+ad−R "
            "converges (spec's box) "
            "| SPR margin | tolerable \\|e\\| | evaluations (s) | result | (c) local stability / runs (evidence) / verdict | paper contradicted |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in EXAMPLES:
        path = TUNED / f"{name}.tune.json"
        if not path.exists():
            raise SystemExit(f"{path} is missing: run python docs/regenerate.py --tuned")
        rec = json.loads(path.read_text(encoding="utf-8"))
        before, best = rec["before"], rec["best"]
        failing = ", ".join(f"`{k}`" for k in before["failing"]) or "none"
        if best is None:
            hyp = [k for k in rec["never_held"] if claim_kind(k) == "hypothesis"]
            named = hyp or rec["never_held"]      # no hypothesis never held: the conclusion none reached
            result = ("no feasible design; no candidate meets " + ", ".join(
                f"`{k}`" + ("" if claim_kind(k) == "hypothesis" else f" ({claim_kind(k)})") for k in named)
                if named else "no feasible design (each required claim held in some candidate, never all together)")
            after = margin = tol = "—"
            if rec.get("refused"):        # the closest candidate met every paper claim: its basin, not certified
                after = f"refused by `closed_loop.verdict`: {_count(rec['refused'])}"
        else:
            result = ("certified" if rec["certified"] else "beyond the paper, verified" if rec["verified"] else
                      "**certificate does not verify**")
            after, margin, tol = _count(best), f"{best['spr_margin']:.4g}", f"{best['tolerable_error']:.4g}"
        closed = contradicted = "—"
        cert_path = TUNED_CERTIFICATES / f"{name}.json"
        if best is not None:
            c = json.loads(cert_path.read_text(encoding="utf-8"))["conclusion"]
            closed = (f"{_word(c['established'], 'closed_loop.local_stability')} / "
                      f"{_word(c['evidence'], 'closed_loop.long_runs')} / "
                      f"{_word(c['established'], 'closed_loop.verdict')}")
            contradicted = "**yes**" if c["paper_contradicted"] else "no"
        rows.append(f"| `{name}` | {'yes' if rec['allow_box'] else 'no'} | {failing} | {_count(before)} | {after} | "
                    f"{margin} | {tol} | {rec['evaluations']} ({rec['search_time']:.0f} s) | {result} | {closed} | "
                    f"{contradicted} |")
    return "\n".join(rows) + "\n"


def parameters_table() -> str:
    """The Markdown table of the tunable parameters (:data:`nmpnn_design.tuning.PARAMETERS`)."""
    from nmpnn_design.tuning import PARAMETERS

    rows = ["| parameter | default range | scale | meaning |", "|---|---|---|---|"]
    rows += [f"| `{p.name}` | [{p.lower:g}, {p.upper:g}] | {'log' if p.log else 'linear'} | {p.description} |"
             for p in PARAMETERS.values()]
    return "\n".join(rows) + "\n"


def expected() -> dict:
    """``{path: text}`` of every generated file as the registry and the certificates say it should be."""
    out = {SCHEMA_FILE: json.dumps(certificate_schema(), indent=1, ensure_ascii=False) + "\n"}
    for path, name, text in ((TABLE_FILE, "claims-table", claims_table), (LIBRARY_FILE, "library-table", library_table),
                             (TUNE_FILE, "tuned-table", tuned_table), (TUNE_FILE, "tune-parameters", parameters_table)):
        current = out.get(path) or path.read_text(encoding="utf-8")   # several blocks may share a file
        if not _block(name).search(current):
            raise SystemExit(f"{path} has no {name} markers")
        out[path] = _block(name).sub(lambda m: m.group(1) + text() + m.group(2), current)
    return out


def write_manifold_figure():
    """docs/figures/manifold_paper_repaired.png: ρ_t along φ for paper_repaired and the case
    docs/cases/paper_repaired_settles_elsewhere.toml (unstable at S*(φ0), stable where its runs settle), with the
    points where the case's long runs settle (paper_repaired's drift: none)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    import nmpnn_design as nd

    fig = Figure(figsize=(11.0, 4.2), constrained_layout=True)
    FigureCanvasAgg(fig)
    panels = fig.subplots(1, 2)
    for panel, (spec, label) in zip(panels, (("paper_repaired", "paper_repaired (long runs drift)"),
                                             (str(DOCS / "cases" / "paper_repaired_settles_elsewhere.toml"),
                                              "paper_repaired_settles_elsewhere (v0.4.0's tuned design)"))):
        design = nd.Design(spec)
        nd.plot_manifold(design.local_stability.along, design.long_runs.reached, Td=design.spec.nn.Td, ax=panel)
        panel.set_title(label, fontsize=9)
    fig.suptitle("slowest transverse rate along the manifold of equilibria (L+ad−R)", fontsize=10)
    fig.savefig(DOCS / "figures" / "manifold_paper_repaired.png", dpi=110)


def write_rate_basin_figure():
    """docs/figures/basins_by_rate_paper_repaired.png: u_L + u_ad − u_R on a 12 × 12 grid of (z1, η), each run classified
    by rate over the long-run horizon (issue 29 item 3) and each converged point coloured by its measured decay rate:
    paper_repaired (its runs drift) and its tuned design (docs/tuned/paper_repaired.toml: they converge)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    import nmpnn_design as nd

    fig = Figure(figsize=(11.0, 4.4), constrained_layout=True)
    FigureCanvasAgg(fig)
    for sub, spec in zip(fig.subfigures(1, 2), ("paper_repaired", str(DOCS / "tuned" / "paper_repaired.toml"))):
        design = nd.Design(spec)
        nd.plot_basins(design.basins(12, laws=["L+ad-R"]), fig=sub, title=design.spec.name)
    fig.savefig(DOCS / "figures" / "basins_by_rate_paper_repaired.png", dpi=110)


def main(argv) -> int:
    if "--certificates" in argv:
        write_certificates()
    if "--figures" in argv:
        write_manifold_figure()
        write_rate_basin_figure()
    if "--tuned" in argv:
        write_tuned([a for a in argv if not a.startswith("--")])
    stale = [path for path, text in expected().items()
             if not path.exists() or path.read_text(encoding="utf-8") != text]
    if "--check" in argv:
        for path in stale:
            print(f"{path} is out of date: run python docs/regenerate.py", file=sys.stderr)
        return 1 if stale else 0
    for path, text in expected().items():
        path.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
