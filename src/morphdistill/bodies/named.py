"""The paper's four fixed bodies (Fig. 2), all horizontal actuators."""

from __future__ import annotations

import numpy as np

from morphdistill.bodies.grid import InvalidBodyError, parse_body

_NAMED_TEXT = {
    "biped": "...../33333/33333/33.33/33.33",
    "worm": "...../...../...../33333/33333",
    "triped": "33333/33333/3.3.3/3.3.3/3.3.3",
    "block": "33333/33333/33333/33333/33333",
}

NAMED_BODIES: tuple[str, ...] = tuple(_NAMED_TEXT)


def named_body(name: str) -> np.ndarray:
    """Return one of the paper's named bodies as a (5, 5) int8 array."""
    try:
        return parse_body(_NAMED_TEXT[name.lower()])
    except KeyError:
        raise InvalidBodyError(
            f"unknown body name {name!r}; known: {', '.join(NAMED_BODIES)} or a text form"
        ) from None


def resolve_body(spec: str, min_actuators: int = 1) -> np.ndarray:
    """A body from a name ('biped') or the text form ('...../33333/...'), validated."""
    from morphdistill.bodies.grid import validate

    spec = spec.strip()
    body = parse_body(spec) if "/" in spec else named_body(spec)
    return validate(body, min_actuators)
