"""Domain errors of the core: each names what went wrong in terms a caller can act on."""

from __future__ import annotations


class ParameterError(ValueError):
    """A physical parameter is out of range; `path` is its dotted name, e.g. "absorber.length".

    The message starts with the path, so `str(exc)` alone still names the parameter.
    """

    def __init__(self, path: str, message: str):
        super().__init__(message if message.startswith(path) else f"{path}: {message}")
        self.path = path


class SingularFrequencyError(ArithmeticError):
    """The track's equations are singular at some frequencies (an undamped resonance).

    `frequency_hz` lists them; `Response.singular` marks them and their results are NaN.
    """

    def __init__(self, frequency_hz: list[float]):
        shown = ", ".join(f"{f:.6g}" for f in frequency_hz[:5])
        more = "" if len(frequency_hz) <= 5 else f" and {len(frequency_hz) - 5} more"
        super().__init__(
            f"singular track equations at {shown}{more} Hz: an undamped resonance (give some "
            "loss factor a positive value, or move the frequency)"
        )
        self.frequency_hz = frequency_hz
