"""The one error base of morphdistill, and the errors shared across stages."""


class MorphdistillError(Exception):
    """Base of every error morphdistill raises about bad input or a run that cannot go on.

    The CLI prints any of them as one line and exits with code 2. Subclasses keep a builtin base
    as well (ValueError, RuntimeError) so `except ValueError` clauses keep catching them.
    """


class UsageError(MorphdistillError):
    """Bad user input: the CLI prints it as one line and exits with code 2."""


def reject_options_with_resume(args: object, options: tuple[str, ...], allowed: str) -> None:
    """Raise UsageError if any run option in `options` was given together with --resume.

    `allowed` names what --resume does accept, for the message.
    """
    given = [o for o in options if getattr(args, o, None) is not None]
    if given:
        flags = ", ".join("--" + g.replace("_", "-") for g in given)
        raise UsageError(
            f"--resume continues from the run's own config; drop {flags} (with --resume "
            f"only {allowed} may be given)"
        )
