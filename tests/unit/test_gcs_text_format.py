"""How `vsbot gcs status` and `watch` print numbers: no "-0.000 m" for a value that rounds to zero."""

from __future__ import annotations

import pytest

from vsbot.commands.gcs import _deg, _fmt


@pytest.mark.parametrize(
    ("value", "unit", "digits", "shown"),
    [(-1e-5, " m", 3, "0.000 m"), (-0.0, "", 3, "0.000"), (-0.0006, " m", 3, "-0.001 m"), (12.3456, " m", 0, "12 m"),
     (None, " m", 3, "-")],
)  # fmt: skip
def test_fmt_rounds_before_the_sign(value, unit, digits, shown) -> None:
    assert _fmt(value, unit, digits) == shown


def test_deg_rounds_before_the_sign() -> None:
    assert (_deg(-1e-9), _deg(-0.01), _deg(None)) == ("0.0 deg", "-0.6 deg", "-")
