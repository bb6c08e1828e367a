"""Vector-map mAP settings: the two named variants of the reference implementations and the classes.

``maptr`` (default; MapTR a6872d8, VAD and HiP-AD evaluate with this code): polylines resampled to 100 points, a
pair of lines is compared only when their 2 m flat-cap / mitre-join buffers intersect, recall / precision / AP in
float32. ``sparsedrive`` (SparseDrive ec0225d): 200 points, every pair compared (distances in torch.cdist's
matrix-product form), the GT simplified at 0.2 m (Douglas-Peucker, topology preserving), float64 AP, and its own
ped-crossing merge. Both: Chamfer thresholds 0.5 / 1.0 / 1.5 m (inclusive), a 60 m x 30 m region.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from hipad_data._enums import parse_mode
from hipad_data.errors import HipadInputError
from hipad_data.metrics.modes import MapVariant

__all__ = ["DEFAULT_KIND_CLASSES", "MAP_CLASSES", "MAP_CLASS_INDEX", "MapConfig", "MapVariant"]

#: The map classes, in MapTR's label order (divider 0, ped_crossing 1, boundary 2): ``MapPolylines.cls`` indexes it.
MAP_CLASSES: tuple[str, ...] = ("divider", "ped_crossing", "boundary")
MAP_CLASS_INDEX = {n: i for i, n in enumerate(MAP_CLASSES)}

#: Cache map element -> map class, by ``kind`` or ``kind:subtype``. nuScenes (MapTR's layers): lane and road
#: dividers, ped-crossing outlines, road boundaries (the outline of road_segment + lane). Bench2Drive has lane
#: lines only: its painted markings (Broken, Solid, SolidSolid) are dividers; Center lines, like nuScenes lane
#: centre lines, are no map class.
DEFAULT_KIND_CLASSES: dict[str, str] = {
    "lane_divider": "divider", "road_divider": "divider", "ped_crossing": "ped_crossing",
    "road_boundary": "boundary", "lane_line:Broken": "divider", "lane_line:Solid": "divider",
    "lane_line:SolidSolid": "divider"}


@dataclass(frozen=True)
class MapConfig:
    """The map metric's settings; defaults are the ``maptr`` variant's. Use :meth:`for_variant` for the others.

    - ``variant``: how the GT ped crossings are built and how distances are computed;
    - ``n_points``: points each polyline is resampled to (arc length, both ends included);
    - ``buffer_m``: the pair gate (each line buffered by this, flat caps, mitre joins); None: no gate;
    - ``gt_simplify_m``: Douglas-Peucker tolerance applied to each GT polyline before resampling; None: none;
    - ``float32``: recall, precision and AP in float32 (MapTR under numpy 1.x) instead of float64;
    - ``thresholds_m``: Chamfer-distance thresholds (a match needs CD <= threshold);
    - ``half_extent_m``: (hx, hy) half sizes of the region along the prediction frame's x and y axes (ego frame:
      30 m forward / backward, 15 m to each side; the lidar frame swaps them, as MapTR's pc_range does);
    - ``kind_classes``: cache element ``kind`` or ``kind:subtype`` -> map class.
    """

    variant: MapVariant = MapVariant.MAPTR
    n_points: int = 100
    buffer_m: float | None = 2.0
    gt_simplify_m: float | None = None
    float32: bool = True
    thresholds_m: tuple[float, ...] = (0.5, 1.0, 1.5)
    half_extent_m: tuple[float, float] = (30.0, 15.0)
    kind_classes: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_KIND_CLASSES))

    def __post_init__(self) -> None:
        object.__setattr__(self, "variant", parse_mode(MapVariant, self.variant, "map.variant"))
        if isinstance(self.n_points, bool) or not isinstance(self.n_points, int) or self.n_points < 2:
            raise HipadInputError(f"must be an integer >= 2, got {self.n_points!r}", field="map.n_points")
        for name in ("buffer_m", "gt_simplify_m"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int | float) or not v > 0):
                raise HipadInputError(f"must be None or > 0, got {v!r}", field=f"map.{name}")
        ths = tuple(float(t) for t in self.thresholds_m)
        if not ths or min(ths) <= 0:
            raise HipadInputError("need at least one threshold, each > 0 m", field="map.thresholds_m")
        object.__setattr__(self, "thresholds_m", ths)
        ext = tuple(float(v) for v in self.half_extent_m)
        if len(ext) != 2 or min(ext) <= 0:
            raise HipadInputError("expected (hx, hy), both > 0 m", field="map.half_extent_m")
        object.__setattr__(self, "half_extent_m", ext)
        bad = sorted(set(self.kind_classes.values()) - set(MAP_CLASSES))
        if bad:
            raise HipadInputError(f"unknown map class {bad[0]!r} (expected one of {', '.join(MAP_CLASSES)})",
                                  field="map.kind_classes")

    @staticmethod
    def for_variant(variant: MapVariant | str, **overrides: Any) -> MapConfig:
        """The settings of a named variant (``maptr`` or ``sparsedrive``), with ``overrides`` on top."""
        v = parse_mode(MapVariant, variant, "map.variant")
        base: dict[str, Any] = {"variant": v}
        if v is MapVariant.SPARSEDRIVE:
            base.update(n_points=200, buffer_m=None, gt_simplify_m=0.2, float32=False)
        return MapConfig(**{**base, **overrides})

    def in_lidar_frame(self) -> MapConfig:
        """The same settings with the region's axes swapped (nuScenes LIDAR_TOP: x right, y forward)."""
        hx, hy = self.half_extent_m
        return MapConfig(**{**self.__dict__, "half_extent_m": (hy, hx)})

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready echo of the settings (for the report)."""
        d = asdict(self)
        d["variant"] = self.variant.value
        d["thresholds_m"] = list(self.thresholds_m)
        d["half_extent_m"] = list(self.half_extent_m)
        return d
