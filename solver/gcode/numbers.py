"""Number text of corrected words: the original style kept, enough decimals, never `-0`."""

from __future__ import annotations

#: Decimals a corrected value needs: 0.0001 mm / 0.0001 deg resolution, and 0.00001 inch
#: (0.000254 mm) in inch programs, so rounding never exceeds a quarter of the axis resolution.
DECIMALS_MM = 4
DECIMALS_DEG = 4
DECIMALS_INCH = 5


def decimals_of(number: str) -> int:
    """Digits after the decimal point of a number as written (`"1."` -> 0, `".25"` -> 2)."""
    dot = number.find(".")
    if dot < 0:
        return 0
    return sum(1 for ch in number[dot + 1:] if ch.isdigit())


def parse_number(number: str) -> float:
    """The value of a number as written (blanks between sign and digits allowed)."""
    return float(number.replace(" ", "").replace("\t", ""))


def format_number(value: float, decimals: int, like: str | None = None) -> str:
    """`value` with `decimals` decimals in the style of `like` (the original number text):
    an explicit `+` and a missing leading zero (`.5`) are kept; no exponent; no `-0`."""
    text = f"{value:.{decimals}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]
    if like is not None:
        stripped = like.replace(" ", "").replace("\t", "")
        if stripped.startswith("+") and not text.startswith("-"):
            text = "+" + text
        body = stripped.lstrip("+-")
        if body.startswith(".") and decimals > 0:
            if text.startswith("0."):
                text = text[1:]
            elif text.startswith("-0."):
                text = "-" + text[2:]
            elif text.startswith("+0."):
                text = "+" + text[2:]
    return text


def round_to(value: float, decimals: int) -> float:
    """`value` rounded as `format_number` would print it."""
    return float(f"{value:.{decimals}f}")
