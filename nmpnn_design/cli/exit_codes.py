"""The exit codes of ``nmpnn-design``, one meaning each: the single definition that the CLI, its commands and the
README's table derive from (a module of its own, so that a command imports it without importing the CLI that
loads the commands)."""

__all__ = ["EXIT_CODES", "EXIT_OK", "EXIT_WRONG", "EXIT_INPUT", "EXIT_INTERNAL", "EXIT_INTERRUPTED", "exit_code_table"]

EXIT_OK, EXIT_WRONG, EXIT_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: Exit codes of ``nmpnn-design``, one meaning each (the single definition; docs derive from it).
EXIT_CODES = {
    EXIT_OK: "success: the command ran (whatever the verdict of an analysis), or `verify` "
             "confirmed every claim",
    EXIT_WRONG: "the certificate is wrong: `verify` found a stored number, verdict, proof or "
                "dependency wrong, or the fresh certificate of `example` or `tune` did not re-verify",
    EXIT_INPUT: "bad input or usage: an unknown option, a bad value, an unreadable or unwritable "
                "path, a malformed spec or certificate; one message `nmpnn-design COMMAND: error: "
                "PARAMETER: ...` on stderr (a spec expression's error adds the expression and a caret under the "
                "fault), no traceback",
    EXIT_INTERNAL: "internal error: a bug of the toolbox (never a verdict); the message names the "
                   "exception and where it happened, please report it",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C): one line on stderr; the files finished before it are kept whole, "
                      "none is left half-written",
}


def exit_code_table() -> str:
    """The Markdown table of :data:`EXIT_CODES` (the README's CLI section holds it verbatim)."""
    rows = [f"| {code} | {meaning} |" for code, meaning in EXIT_CODES.items()]
    return "\n".join(["| exit code | meaning |", "|---|---|", *rows])
