"""The studies behind the paper's figures (Figs. 3, 4, 7-10) and its Table 2 cross-sections."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from services.results.series import VariantSeries, read_variants

#: Table 2 of the paper: (case, bottom (width, height) m, I1 1e-8 m^4, upper (w, h) m, I2 1e-8 m^4),
#: one side of the rail web.
TABLE2 = (
    (1, (0.033, 0.027), 5.4, (0.03, 0.0127), 0.5),
    (2, (0.03, 0.03), 6.7, (0.03, 0.0127), 0.5),
    (3, (0.0225, 0.04), 12.0, (0.03, 0.0127), 0.5),
    (4, (0.03, 0.03), 6.7, (0.033, 0.012), 0.4),
    (5, (0.03, 0.03), 6.7, (0.03, 0.0127), 0.5),
    (6, (0.03, 0.03), 6.7, (0.017, 0.023), 1.7),
)


@dataclass(frozen=True)
class PaperStudy:
    """One study behind a figure: its document and a legend label per variant (in order)."""

    key: str
    caption: str
    labels: tuple[str, ...]
    document: dict[str, Any]


def _section(wh: tuple[float, float]) -> dict[str, float]:
    return {"width": wh[0], "height": wh[1]}


def paper_studies(count: int = 800) -> list[PaperStudy]:
    """The studies of Figs. 3, 4 and 7-10 on `count` log-spaced frequencies from 50 to 3000 Hz."""
    freq = {"start": 50, "stop": 3000, "count": int(count), "spacing": "log"}
    beam = {"model": "beam", "length": 1.2}

    def study(key: str, caption: str, position: str,
              variants: Sequence[tuple[str, dict[str, Any]]]) -> PaperStudy:
        doc = {"name": f"paper-{key}", "absorber": beam, "excitation": {"position": position},
               "frequencies": freq, "outputs": {"absorber_modes": True},
               "variants": [{"name": label, **partial} for label, partial in variants]}
        return PaperStudy(key, caption, tuple(label for label, _ in variants), doc)

    with_without: list[tuple[str, dict[str, Any]]] = [
        ("without absorber", {"absorber": None}), ("with 1.2 m absorber", {"absorber": beam})]
    lengths: list[tuple[str, dict[str, Any]]] = [
        ("mass-spring model (1.2 m)", {"absorber": {"model": "rigid", "length": 1.2}})] + [
        (f"{length} m", {"absorber": {"model": "beam", "length": length}})
        for length in (0.6, 1.2, 2.4)]

    def sections(cases: Sequence[int]) -> list[tuple[str, dict[str, Any]]]:
        return [(f"case {case}", {"absorber": {**beam, "bottom": _section(b),
                                               "upper": _section(u)}})
                for case, b, _, u, _ in TABLE2 if case in cases]

    return [
        study("fig3", "unit force at mid-span, 0.3 m from the absorber's centre", "midspan",
              with_without),
        study("fig4", "unit force above a sleeper, at the absorber's centre", "sleeper",
              with_without),
        study("fig7", "absorber length, force at mid-span", "midspan", lengths),
        study("fig8", "absorber length, force above a sleeper", "sleeper", lengths),
        study("fig9", "bottom-bar cross-section (Table 2 cases 1-3), force at mid-span",
              "midspan", sections((1, 2, 3))),
        study("fig10", "upper-bar cross-section (Table 2 cases 4-6), force at mid-span",
              "midspan", sections((4, 5, 6))),
    ]


def labelled_variants(study: PaperStudy, results: Mapping[str, Any]) -> list[VariantSeries]:
    """The study's variants from its results document, with the paper's labels."""
    variants = results.get("variants") or []
    if len(variants) != len(study.labels):
        raise ValueError(f"{study.key}: expected {len(study.labels)} variants in the results, "
                         f"got {len(variants)}")
    doc = dict(results)
    doc["variants"] = [{**v, "label": label} for v, label in zip(variants, study.labels,
                                                                   strict=True)]
    return read_variants(doc)
