"""The evaluation-condition grammar, shared by report rows and by the benchmark that produces them.

- ``full``: every view available;
- ``missing:<CAM>``: camera ``CAM`` missing in the current frame;
- ``persistent:<CAM>``: camera ``CAM`` missing in every frame of an item (a camera that failed and stays
  failed);
- ``random:<k>``: ``k`` views missing;
- ``persistent-random:<k>``: ``k`` views missing in every frame;
- ``corruption:<name>:<severity>``: a MapBench corruption at ``easy`` / ``moderate`` / ``hard``.

:func:`parse_condition` checks the syntax alone when it is given nothing else (a report's rows name a rig the
reader may not have), and also the camera names, ``k`` and the corruption tables when it is given them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from safemap_geo.utils.conventions import SEVERITIES

__all__ = ["KINDS", "SEVERITIES", "Condition", "parse_condition"]

KINDS: tuple[str, ...] = ("full", "missing", "persistent", "random", "persistent-random", "corruption")
_SYNTAX = (
    "'full', 'missing:<CAM>', 'persistent:<CAM>', 'random:<k>', 'persistent-random:<k>' or "
    "'corruption:<name>:<severity>'"
)


@dataclass(frozen=True)
class Condition:
    """A parsed condition; ``str(condition)`` gives back the canonical string."""

    kind: str
    camera: str | None = None
    k: int | None = None
    corruption: str | None = None
    severity: object | None = None

    @property
    def persistent(self) -> bool:
        """Whether the missing views stay missing in a sequence's previous frames."""
        return self.kind in ("persistent", "persistent-random")

    @property
    def arg(self) -> str | int | None:
        """The camera, ``k`` or corruption name: what a condition's rows are grouped by within its kind."""
        return {
            "missing": self.camera,
            "persistent": self.camera,
            "random": self.k,
            "persistent-random": self.k,
            "corruption": self.corruption,
        }.get(self.kind)

    def __str__(self) -> str:
        if self.kind in ("missing", "persistent"):
            return f"{self.kind}:{self.camera}"
        if self.kind in ("random", "persistent-random"):
            return f"{self.kind}:{self.k}"
        if self.kind == "corruption":
            return f"corruption:{self.corruption}:{self.severity}"
        return "full"


def parse_condition(
    text: str,
    camera_names: Sequence[str] | None = None,
    corruptions: Sequence[str] | None = None,
    severities: Sequence[object] | None = None,
) -> Condition:
    """Parse one condition string.

    Args:
        text: e.g. ``"missing:CAM_BACK"``.
        camera_names: the rig's cameras; when given, ``missing:`` / ``persistent:`` must name one of them and
            ``k`` must lie in ``[1, N-1]``.
        corruptions: the known corruption names (None: any non-empty name).
        severities: the known severities, matched by their string (None: :data:`SEVERITIES`).

    Raises:
        ValueError: ``unknown condition '<text>': <reason>``.
    """

    def fail(reason: str) -> ValueError:
        return ValueError(f"unknown condition {text!r}: {reason}")

    if not isinstance(text, str) or not text:
        raise ValueError(f"unknown condition {text!r}: a condition is a non-empty string, one of {_SYNTAX}")
    kind, _, rest = text.partition(":")
    if kind == "full" and text == "full":
        return Condition("full")
    if kind in ("missing", "persistent"):
        if not rest or ":" in rest:
            raise fail(f"{kind}:<CAM> needs one camera name")
        if camera_names is not None and rest not in camera_names:
            raise fail(f"unknown camera {rest!r}; this rig has {list(camera_names)}")
        return Condition(kind, camera=rest)
    if kind in ("random", "persistent-random"):
        if not rest.isdigit():
            raise fail(f"{kind}:<k> needs an integer k")
        k = int(rest)
        upper = len(camera_names) - 1 if camera_names is not None else None
        if k < 1 or (upper is not None and k > upper):
            raise fail(f"k must lie in [1, {upper if upper is not None else 'N-1'}]")
        return Condition(kind, k=k)
    if kind == "corruption":
        name, _, sev = rest.partition(":")
        if not name or not sev:
            raise fail("corruption:<name>:<severity> needs both parts")
        if corruptions is not None and name not in corruptions:
            raise fail(f"unknown corruption {name!r}; known: {list(corruptions)}")
        known = SEVERITIES if severities is None else tuple(severities)
        severity = next((s for s in known if str(s) == sev), None)
        if severity is None:
            raise fail(f"unknown severity {sev!r}; known: {[str(s) for s in known]}")
        return Condition("corruption", corruption=name, severity=severity)
    raise fail(f"expected {_SYNTAX}")
