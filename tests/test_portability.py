"""Portable verdicts (issue 21): every committed certificate verifies on this machine and on one without a C
compiler, with the same result; a verdict decided in floating point does not flip between machines.

The certificates are the ones committed in certificates/ (:data:`helpers.COMMITTED_CERTIFICATES`: the paper's,
the library's, the tuned designs'); without a compiler the evidence runs and the local-stability analysis use
CVODES instead of the compiled stepper, so every number is recomputed by another integrator.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers import COMMITTED_CERTIFICATES, ROOT, NoCompilerVerification, verified_here

import nmpnn_design as nd
from nmpnn_design.claims.certificate import load_certificate
from nmpnn_design.closed_loop.local_stability import decide


def outcomes(report: dict) -> list:
    return [(c["key"], c["outcome"], c["stored_holds"], c["recomputed_holds"]) for c in report["checks"]]


def test_every_committed_certificate_is_covered():
    """What the verifications cover is every certificate docs/regenerate.py writes: the paper's two, one per library
    example, one per committed tuned spec (docs/tuned/*.toml)."""
    from nmpnn_design.model.examples import EXAMPLES

    names = {str(p.relative_to(ROOT / "certificates")) for p in COMMITTED_CERTIFICATES}
    paper = ("paper", "paper_affine", "paper_repaired")
    expected = ({"paper.json", "paper_repaired.json"} | {f"library/{n}.json" for n in EXAMPLES if n not in paper}
                | {f"tuned/{p.stem}.json" for p in (ROOT / "docs" / "tuned").glob("*.toml")})
    assert names == expected and "tuned/van_de_vusse.json" in names


@pytest.mark.slow
@pytest.mark.parametrize("path", COMMITTED_CERTIFICATES, ids=lambda p: str(p.relative_to(ROOT / "certificates")))
def test_committed_certificate_verifies_here(path):
    report = verified_here(path)
    assert report["passed"], "\n".join(map(str, outcomes(report)))


@pytest.mark.slow
def test_committed_certificates_verify_without_a_compiler_with_the_same_result():
    """Item 2: ``nmpnn-design verify`` of every committed certificate with compilers hidden (PATH stripped, CC
    unset, an empty cache) exits 0, and every check's outcome and verdicts equal those of the verification here."""
    code, results, stderr = NoCompilerVerification.result()
    assert "no C compiler found" in stderr, stderr[-3000:]
    assert [r["certificate"] for r in results] == [str(p) for p in COMMITTED_CERTIFICATES], stderr[-3000:]
    failed = [(r["certificate"], [c for c in r["checks"] if c["outcome"] != "confirmed"]) for r in results
              if not r["passed"]]
    assert code == 0 and not failed, failed
    for path, there in zip(COMMITTED_CERTIFICATES, results):
        assert outcomes(there) == outcomes(verified_here(path)), path


def test_one_or_two_threads_verify_alike(monkeypatch):
    """Item 1: the number of threads of the batched runs does not change a verification."""
    from nmpnn_design.closed_loop import simulate

    path = ROOT / "certificates" / "paper_repaired.json"
    monkeypatch.setattr(simulate, "_cpus", lambda: 1)
    one = nd.verify_certificate(load_certificate(path)).to_dict()
    monkeypatch.setattr(simulate, "_cpus", lambda: 2)
    two = nd.verify_certificate(load_certificate(path)).to_dict()
    assert one["passed"] and outcomes(one) == outcomes(two)


def test_a_stored_verdict_is_judged_by_its_stored_numbers_not_by_the_recomputed_ones():
    """Item 1: the local-stability verdict is ``decide`` of the stored numbers; a transverse spectral radius on the
    edge of its band (here 1 − τ, where a recomputation a hair away may land on either side) keeps its stored
    verdict, and verify accepts a recomputation within τ + τ′."""
    base = dict(residual=1e-17, jacobian_mismatch=1e-11, invariance=1e-12, manifold_dimension=2, transverse_singular_value=1e-8,
                manifold_order=2.0, radius_tolerance=1e-8)
    assert decide(**base, transverse_spectral_radius=1 - 2e-8) == (True, [])
    assert decide(**base, transverse_spectral_radius=1 - 0.5e-8)[0] is None
    assert decide(**base, transverse_spectral_radius=1 + 2e-8)[0] is False
    holds, problems = decide(**(base | dict(manifold_order=1.1)), transverse_spectral_radius=0.5)
    assert holds is None and "re-solve test" in problems[0]
    holds, problems = decide(**(base | dict(residual=1e-6)), transverse_spectral_radius=1.5)
    assert holds is None and "not a fixed point" in problems[0]
    holds, problems = decide(**(base | dict(transverse_singular_value=1e-13)), transverse_spectral_radius=0.5)
    assert holds is None and "not separated" in problems[0]
    assert decide(**(base | dict(transverse_singular_value=1e-13)), transverse_spectral_radius=1.5)[0] is False
    holds, problems = decide(**(base | dict(invariance=1e-3)), transverse_spectral_radius=1.5)
    assert holds is None and "moves the tangent space" in problems[0]
    assert decide(**(base | dict(manifold_dimension=0, transverse_singular_value=1e-3, invariance=0.0,
                                 manifold_order=None)), transverse_spectral_radius=0.5) == (True, [])


def test_the_recomputed_number_may_differ_within_the_stored_tolerance(monkeypatch):
    """verify on another machine, simulated by moving the number verify recomputes: a recomputed ρ_t that differs
    from the stored one by less than τ + τ′ leaves the certificate confirmed, since the stored
    verdict follows from the stored number; beyond τ + τ′ it is wrong."""
    import dataclasses

    from helpers import certificate

    from nmpnn_design.claims import theorem3 as closed_loop
    from nmpnn_design.claims.certificate import decode

    cert = certificate("boost_converter")
    local = next(c for c in cert["claims"] if c["key"] == "closed_loop.local_stability")
    n = decode(local["numbers"])
    assert local["holds"] is True, "the boost converter's loop is the locally stable case this test needs"
    tau = n["radius_tolerance"]
    assert np.isfinite(tau) and tau >= 1e-8
    genuine = closed_loop.stability_of

    def moved(shift):
        def stability_of(*args, **kwargs):
            result = genuine(*args, **kwargs)
            return dataclasses.replace(result, transverse_spectral_radius=n["transverse_spectral_radius"] + shift)
        return stability_of
    monkeypatch.setattr(closed_loop, "stability_of", moved(1.5 * tau))
    report = nd.verify_certificate(cert)
    check = next(c for c in report.checks if c.key == "closed_loop.local_stability")
    assert report.passed and "± " in check.message, report.table()
    monkeypatch.setattr(closed_loop, "stability_of", moved(3 * tau))
    report = nd.verify_certificate(cert)
    check = next(c for c in report.checks if c.key == "closed_loop.local_stability")
    assert check.outcome == "wrong" and "transverse_spectral_radius" in check.message


@pytest.mark.parametrize("factor", [1.9, 8.0])
def test_a_stable_verdict_cannot_be_stored_undecided_by_widening_its_tolerance(factor):
    """Issue 27 item 3 (the review's hole 4): τ may differ from the recomputed τ′ by TOLERANCE_FACTOR (2) only.
    The boost converter's ρ_t lies 7τ′ below 1, outside the threshold band 5τ′: widened 8 times τ is refused as
    not the error estimate; widened 1.9 times (accepted as an estimate) it still decides 'stable', so a stored
    'undecided' is not what the stored numbers say."""
    from helpers import certificate

    from nmpnn_design.claims import theorem3 as closed_loop
    from nmpnn_design.claims.certificate import decode, encode

    assert closed_loop.LocalStabilityClaim.TOLERANCE_FACTOR == 2.0
    cert = certificate("boost_converter")
    local = next(c for c in cert["claims"] if c["key"] == "closed_loop.local_stability")
    n = decode(local["numbers"])
    gap = (1 - n["transverse_spectral_radius"]) / n["radius_tolerance"]
    assert local["holds"] is True and gap > 2 * closed_loop.LocalStabilityClaim.TOLERANCE_FACTOR + 1
    local["numbers"]["radius_tolerance"] = encode(factor * n["radius_tolerance"])
    local["holds"] = None
    report = nd.verify_certificate(cert)
    check = next(c for c in report.checks if c.key == "closed_loop.local_stability")
    assert check.outcome == "wrong", report.table()
    assert ("radius_tolerance" in check.message) == (factor > 2), check.message
