"""What a study asks to be computed besides the point receptance."""

from __future__ import annotations

from pydantic import Field, field_validator

from schemas.base import MAX_TRANSFER_POINTS, Coordinate, Flag, Model


class OutputOptions(Model):
    """Requested outputs; the point receptance at the force is always computed."""

    transfer_z: list[Coordinate] = Field(
        default_factory=list, max_length=MAX_TRANSFER_POINTS,
        description="positions on the rail (m, same axis as excitation z) for transfer receptances")
    decay_rate_5span: Flag = Field(True, description="decay rate over 5 spans (paper), dB/m")
    decay_rate_en15461: Flag = Field(True, description="EN 15461 decay rate, dB/m")
    energy: Flag = Field(True, description="vibration energy of rail, bottom and upper bars")
    rigid_bending: Flag = Field(True, description="bars' energy split into rigid-body and bending")
    absorber_modes: Flag = Field(False, description="absorber natural frequencies, rail fixed")
    forces: Flag = Field(False, description="pad and absorber spring forces (archive only)")

    @field_validator("transfer_z")
    @classmethod
    def _distinct(cls, values: list[float]) -> list[float]:
        seen: dict[float, int] = {}
        for i, z in enumerate(values):
            if z in seen:
                raise ValueError(f"transfer_z[{i}] = {z} m repeats transfer_z[{seen[z]}]")
            seen[z] = i
        return values
