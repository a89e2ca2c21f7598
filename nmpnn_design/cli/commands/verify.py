"""``nmpnn-design verify CERT.json [CERT.json ...] [--json PATH|-]``: re-check every claim without trusting the
file.

Each certificate is verified on its own (nothing computed for one is used for another).  Exit 0 if every
stored verdict and number of every certificate is confirmed, 1 if one is wrong (a field outside the closed schema
included), 2 if a file is unreadable, not strict JSON, of an unknown schema version or above the size limits
(``--allow-large`` lifts them; the reason on standard error), 3 if a verifier itself failed (an internal error); with several certificates the
largest of their codes.  ``--json PATH`` (``-``: standard output, the tables then go to standard error) writes
``[{"certificate": path, "exit_code": code, "passed": bool, "checks": [...]}, ...]``.
"""

from __future__ import annotations

import sys

from ...claims.certificate import MAX_FILE_BYTES, MAX_PROOF_NODES_TOTAL, load_certificate
from ...core.errors import CertificateError
from ...core.validate import OVERRIDE_FLAG
from ..exit_codes import EXIT_INPUT, EXIT_INTERNAL, EXIT_OK, EXIT_WRONG
from ._checks import input_file, json_option, text_stream, write_json

__all__ = ["HELP", "add_arguments", "run"]

HELP = "re-verify certificates (exit 0 confirmed, 1 wrong, 2 unreadable, 3 internal error)"


def add_arguments(parser):
    parser.add_argument("certificate", type=input_file, nargs="+", help="certificate JSON file(s)")
    json_option(parser, "the checks")
    parser.add_argument(OVERRIDE_FLAG, action="store_true",
                        help=f"verify also a certificate above the size limits (a file over "
                             f"{MAX_FILE_BYTES // 2**20} MiB, a closed loop estimated above the limits of "
                             f"'design', more than {MAX_PROOF_NODES_TOTAL} proof nodes)")


def _verify_one(path, out, allow_large: bool) -> dict:
    from ...claims.verify import verify_certificate  # the verifiers (casadi, solvers): not needed to parse

    try:
        cert = load_certificate(path, allow_large=allow_large)
        report = verify_certificate(cert, allow_large=allow_large)
    except CertificateError as exc:
        print(f"nmpnn-design verify: error: {path}: {exc}", file=sys.stderr)
        return {"certificate": str(path), "exit_code": EXIT_INPUT, "passed": False, "error": str(exc), "checks": []}
    print(report.table(), file=out)
    if report.internal_errors:
        print("\nINTERNAL ERROR in a verifier (a bug of the toolbox, not a verdict on the certificate)", file=out)
        code = EXIT_INTERNAL
    else:
        print("\nall claims confirmed" if report.passed else "\nVERIFICATION FAILED", file=out)
        code = EXIT_OK if report.passed else EXIT_WRONG
    return {"certificate": str(path), "exit_code": code, **report.to_dict()}


def run(args) -> int:
    out = text_stream(args)
    results = []
    for i, path in enumerate(args.certificate):
        if len(args.certificate) > 1:
            print(("\n" if i else "") + f"== {path} ==", file=out)
        results.append(_verify_one(path, out, args.allow_large))
    if args.json is not None:
        write_json(args.json, results)
    return max(r["exit_code"] for r in results)
