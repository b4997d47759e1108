"""Marking parameters and the national marking standards the pattern check knows."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ParameterError
from ..params import validate


@dataclass(frozen=True)
class MarkingStandard:
    """Geometry of a national lane-marking standard, m."""

    name: str
    dash_length: float      # broken-line stripe
    gap_length: float       # gap between stripes
    line_width: float       # broken and solid lines
    zebra_width: float      # zebra-crossing bar
    zebra_gap: float        # between zebra bars
    source: str

    @property
    def period(self) -> float:
        """Length of one dash plus one gap along a broken line, m."""
        return self.dash_length + self.gap_length


#: Presets.  nl is the seed paper's (section 3.3: 3 m dashes, 9 m gaps, 0.15 m lines; CROW).
STANDARDS = {
    "nl": MarkingStandard("nl", 3.0, 9.0, 0.15, 0.5, 0.5,
                          "CROW / RVV 1990 (NL): broken line 3 m + 9 m, 0.15 m wide; zebra bars 0.5 m"),
    "nl-short": MarkingStandard("nl-short", 1.0, 3.0, 0.10, 0.5, 0.5,
                                "CROW (NL) urban broken line 1 m + 3 m, 0.10 m wide"),
    "de": MarkingStandard("de", 6.0, 12.0, 0.15, 0.5, 0.5,
                          "RMS (DE) Leitlinie on motorways 6 m + 12 m, 0.15 m wide"),
    "us": MarkingStandard("us", 3.048, 9.144, 0.15, 0.6, 0.6,
                          "MUTCD 3A (US): broken line 10 ft + 30 ft, 4-6 in wide"),
}


def _f(default, help_, rng=None, **extra):
    meta = {"help": help_}
    if rng is not None:
        meta["range"] = rng
    meta.update(extra)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class MarkingParams:
    """Road-marking extraction from a top-down raster (seed paper 002, section 3.4)."""

    standard: str = _f("nl", "marking standard of the pattern check: " + ", ".join(STANDARDS))
    source: str = _f("auto", "auto (RGB where the cloud has it, else intensity), rgb or intensity")
    resolution: float = _f(0.02, "raster pixel size, m (paper: 0.02)", (0, 1.0))
    road_surface: bool = _f(True, "restrict the search to the carriageway (local RANSAC planes)")
    background_window: float = _f(1.0, "side of the window of the local background brightness, m (wider than "
                                       "any marking is wide)", (0, 20.0))
    min_contrast: float = _f(1.8, "white: brightness at least this many times the local background (shadow-proof: "
                                  "a shadow darkens paint and road alike)", (1.0, 100.0))
    max_saturation: float = _f(0.25, "white: HSV saturation at most this (paint is grey-white)", (0, 1.0))
    intensity_min_contrast: float = _f(1.5, "intensity path: intensity at least this many times the local "
                                            "background", (1.0, 100.0))
    close_size: float = _f(0.08, "morphological closing of the white mask (bridges worn paint), m", (0, 1.0),
                           strict_lower=False)
    min_area: float = _f(0.02, "smallest white blob considered, m2", (0, 100.0))
    length_tolerance: float = _f(0.45, "dash length within this of the standard's, m", (0, 10.0))
    width_tolerance: float = _f(0.05, "line width within this of the standard's, m", (0, 1.0))
    min_rectangularity: float = _f(0.80, "blob area over its best-fit rectangle's area, at least", (0, 1.0))
    solid_min_length: float = _f(5.0, "a line of the standard's width at least this long is a solid line, m", (0, 1000.0))
    solid_piece_length: float = _f(5.0, "long lines are cut into rectangles about this long (curves), m", (0.5, 1000.0))
    heading_tolerance_deg: float = _f(4.0, "dashes of one line: heading agreement, degrees", (0, 45.0))
    lateral_tolerance: float = _f(0.15, "dashes of one line: offset across the line, m", (0, 5.0))
    phase_tolerance: float = _f(0.6, "dashes of one line: spacing within this of a whole number of periods, m",
                                (0, 20.0))
    min_radius: float = _f(40.0, "tightest road curve the pattern check allows, m", (1.0, 1e6))
    lane_separation: float = _f(2.0, "a dash this close across a dash line but off its pattern is false, m", (0, 20.0))
    split_fused: bool = _f(True, "split a dash from a wider marking it touches (a zebra bar): the standard's dash "
                                 "rectangle from the free end of the line-wide stub (markings.fused)")
    accept_worn: bool = _f(True, "accept a dash the pattern predicts where worn paint runs along all of its rectangle "
                                 "(worn_min_paint of it white, every worn_bin_length stretch at least worn_min_bin; or over "
                                 "neighbour_max_bare white with no stretch longer than worn_bin_length bare; not on a "
                                 "solid line); such a place is no evidence against its neighbours' pattern")
    # a worn dash keeps about (1 - wear) of its paint in patches (the simulator wears 0.2-0.7 off); bare road
    # and the gaps between other markings show none: set from the one worn miss of seeds 1-3, 11-21, 31, 32
    # (0.70 white, weakest stretch 0.50) and the simulator's wear range, not from the report seeds
    worn_min_paint: float = _f(0.35, "worn dash: share of its rectangle that must be white", (0, 1.0))
    worn_min_bin: float = _f(0.15, "worn dash: white share every worn_bin_length stretch along it must reach (a dash "
                                   "line across bars with gaps between them, or a lone patch, leaves bare stretches)",
                             (0, 1.0))
    worn_bin_length: float = _f(0.3, "worn dash: length of the stretches checked along it, m (a neighbour place "
                                     "over neighbour_max_bare white with no bare stretch longer than this is a worn "
                                     "dash, no bare road)", (0, 3.0))
    worn_end_slack: float = _f(0.02, "a worn dash placed by the pattern: an end of its standard rectangle at most this "
                                     "far past the worn paint's own end is still a painted corner, m (one pixel)",
                               (0, 1.0), strict_lower=False)
    min_coverage: float = _f(0.8, "a missing dash is predicted only where the scan covers this share of it",
                             (0, 1.0))
    # The thresholds below were set on dev seeds 1-3, 11-21, 61-69 (sessions 15-17): the fused split, and the
    # neighbour places one period from a dash (markings.neighbours, markings.arc)
    fused_min_area: float = _f(0.5, "fused split: the part wider than a line must cover this, m2 (a zebra bar "
                                    "0.5 x 3 m is 1.5; an arrow head opens to well under 0.2)", (0, 100.0))
    fused_min_stub: float = _f(0.2, "fused split: the dash's stub must reach this far out of the wide part, m "
                                    "(shorter stubs are left to the pattern)", (0, 3.0))
    fused_end_reach: float = _f(0.3, "fused split: the dash's free end is searched this far either side of its "
                                     "pixels' end, m (the brightness falls to mid-level between paint and road there)",
                                (0, 1.5))
    min_painted: float = _f(0.9, "share of a dash rectangle's core that must be white for it to be a dash painted "
                                 "into another marking (the fused split, a predicted dash, a neighbour place's "
                                 "paint along an arc)", (0, 1.0))
    core_width: float = _f(2.0 / 3.0, "share of the line width judged as its core (its middle 0.10 of 0.15 m: a pose "
                                      "2 cm off leaves the edge rows half bare)", (0, 1.0))
    whole_min_paint: float = _f(0.5, "paint runs along a whole dash rectangle: at least this share of it white (also "
                                     "what the place straight one period on needs to show a dash)", (0, 1.0))
    whole_min_bin: float = _f(0.25, "paint runs along a whole dash rectangle: every worn_bin_length stretch at least "
                                    "this share white (an arc crossing a line beside it paints the middle only)",
                              (0, 1.0), strict_lower=False)
    neighbour_min_seen: float = _f(0.25, "a place one period from a dash that the scan cuts: it still counts (a dash "
                                         "seen there, or bare road) where at least this share of it is scanned",
                                   (0, 1.0))
    neighbour_max_bare: float = _f(0.1, "a partly scanned neighbour place shows no dash where at most this share of "
                                        "its scanned part is white", (0, 1.0), strict_lower=False)
    neighbour_wide_ratio: float = _f(0.6, "paint at a neighbour place shows a dash only where a rectangle three line "
                                          "widths wide is at most this times as white as the line's (a wider patch "
                                          "is no dash)", (0, 1.0))
    road_heading_reach: float = _f(8.0, "the road's heading at a place comes from an accepted solid line at most this "
                                        "far across, m (an arc must arrive at it within heading_tolerance_deg)",
                                   (0, 100.0))
    refine_shift: float = _f(0.06, "a neighbour dash found along an arc is refined by shifts across up to this, m "
                                   "(the arcs' ends lie 5 cm apart, the line is 15 cm wide)", (0, 1.0),
                             strict_lower=False)
    refine_shift_step: float = _f(0.02, "step of those shifts, m", (0, 1.0))
    refine_turn_deg: float = _f(1.0, "... and turns up to this, degrees", (0, 10.0), strict_lower=False)
    refine_turn_step_deg: float = _f(0.5, "step of those turns, degrees", (0, 10.0))

    def __post_init__(self):
        validate(self)
        if self.standard not in STANDARDS:
            raise ParameterError(f"MarkingParams.standard = {self.standard!r}: use one of {', '.join(STANDARDS)}")
        if self.source not in ("auto", "rgb", "intensity"):
            raise ParameterError(f"MarkingParams.source = {self.source!r}: use auto, rgb or intensity")

    @property
    def pattern(self) -> MarkingStandard:
        """The :class:`MarkingStandard` preset that ``standard`` names."""
        return STANDARDS[self.standard]
