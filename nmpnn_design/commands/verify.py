"""``nmpnn-design verify CERT.json``: re-check every claim without trusting the file.

Exit 0 if every stored verdict and number is confirmed, 1 if any is wrong, 2 if the file is
unreadable or of an unknown schema version, 3 if a verifier itself failed (an internal error).
"""

from __future__ import annotations

from ..certificate import load_certificate
from ..cli import EXIT_INTERNAL, EXIT_OK, EXIT_WRONG
from ..verify import verify_certificate
from ._checks import input_file

__all__ = ["HELP", "add_arguments", "run"]

HELP = "re-verify a certificate (exit 0 confirmed, 1 wrong, 2 unreadable, 3 internal error)"


def add_arguments(parser):
    parser.add_argument("certificate", type=input_file, help="certificate JSON")


def run(args) -> int:
    cert = load_certificate(args.certificate)        # CertificateError -> exit 2 in cli.main
    report = verify_certificate(cert)
    print(report.table())
    if report.internal_errors:
        print("\nINTERNAL ERROR in a verifier (a bug of the toolbox, not a verdict on the certificate)")
        return EXIT_INTERNAL
    print("\nall claims confirmed" if report.passed else "\nVERIFICATION FAILED")
    return EXIT_OK if report.passed else EXIT_WRONG
