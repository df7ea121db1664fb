"""SI unit strings -> FMI ``UnitDefinitions`` base-unit exponents (used by the FMU slave's
model description)."""
from __future__ import annotations

import re


# --------------------------------------------------------------------------------------------
# units -> FMI UnitDefinitions
# --------------------------------------------------------------------------------------------
_BASE_EXPONENTS = {  # SI base-unit exponents (kg, m, s, A, K, mol, cd, rad) of known symbols
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "K": {"K": 1},
    "mol": {"mol": 1}, "cd": {"cd": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
    "Hz": {"s": -1}, "1": {},
}


def base_unit_exponents(unit: str) -> dict[str, int] | None:
    """SI exponents of a Modelica-style unit string ("N.m.s/rad", "m/s2"), None if unknown."""
    total: dict[str, int] = {}
    parts = unit.split("/")
    if len(parts) > 2 or not unit:
        return None
    for sign, part in zip((1, -1), parts):
        for token in part.split("."):
            match = re.fullmatch(r"([A-Za-z]+|1)(-?\d+)?", token)
            if not match or match.group(1) not in _BASE_EXPONENTS:
                return None
            power = int(match.group(2) or 1) * sign
            for base, exponent in _BASE_EXPONENTS[match.group(1)].items():
                total[base] = total.get(base, 0) + exponent * power
    return {k: v for k, v in total.items() if v}


