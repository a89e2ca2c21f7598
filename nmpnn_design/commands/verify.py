"""``nmpnn-design verify CERT.json``: re-check every claim without trusting the file.

Exit 0 if every stored verdict and number is confirmed, 1 if any is wrong, 2 if the file is
unreadable or of an unknown schema version.
"""

from __future__ import annotations

from pathlib import Path

from ..certificate import load_certificate
from ..verify import verify_certificate

HELP = "re-verify a certificate (exit 0 confirmed, 1 wrong, 2 unreadable)"


def add_arguments(parser):
    parser.add_argument("certificate", type=Path, help="certificate JSON")


def run(args) -> int:
    cert = load_certificate(args.certificate)        # CertificateError -> exit 2 in cli.main
    report = verify_certificate(cert)
    print(report.table())
    print("\nall claims confirmed" if report.passed else "\nVERIFICATION FAILED")
    return 0 if report.passed else 1
