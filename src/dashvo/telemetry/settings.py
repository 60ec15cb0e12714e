"""The recording settings a GoPro writes into its MP4: model, lens mode and field of view.

GoPro cameras (HERO7 on, MAX) write a GPMF device "Global Settings" into the MP4's
`moov/udta/GPMF` box: MINF (model), VFOV (lens mode letter), ZFOV (diagonal field of view,
deg; the MAX writes it, HERO7 does not), EISE (electronic stabilisation). They describe the
image the recording holds, so a run without a camera file can start from the lens instead
of a guess.
The box is read here with a few seeks: PyAV does not expose `udta`, and an MP4 box walk to
one box is too small a job for a dependency (pymp4 and mutagen parse whole files).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from enum import Enum
from typing import BinaryIO

from dashvo.camera.model import CameraModel
from dashvo.errors import FormatError
from dashvo.telemetry import klv

MAX_SETTINGS_BYTES = 1 << 20  # the GPMF box holds kilobytes; more is not a GoPro's
# a lens whose mode the recording does not name is taken as a fisheye above this diagonal
# field of view (deg): no pinhole lens of an action or dash camera reaches it
FISHEYE_FROM_DEG = 120.0


class LensMode(Enum):
    """GoPro's lens (digital lens) modes, by their VFOV letter. The wide modes keep the
    lens's barrel (fisheye-like) projection; Linear is dewarped to a pinhole's."""

    WIDE = "W"
    SUPERVIEW = "S"
    HYPERVIEW = "H"
    MAX_SUPERVIEW = "M"
    LINEAR = "L"
    NARROW = "N"

    @property
    def fisheye(self) -> bool:
        return self not in (LensMode.LINEAR, LensMode.NARROW)

    @property
    def stretched(self) -> bool:
        """SuperView and HyperView stretch a taller image to 16:9, the sides the most: no
        radial lens model is exact for them."""
        return self in (LensMode.SUPERVIEW, LensMode.HYPERVIEW, LensMode.MAX_SUPERVIEW)


@dataclass(frozen=True)
class GoProSettings:
    """What the recording says about its camera: `model` ("GoPro Max", "HERO7 Black"),
    `lens` (None when the letter is not known), `diagonal_fov_deg` (None where not written: HERO7),
    `stabilised` (electronic stabilisation on)."""

    model: str
    lens: LensMode | None
    lens_letter: str
    diagonal_fov_deg: float | None
    stabilised: bool | None

    def describe(self) -> str:
        """One line for warnings: model, lens mode, diagonal field of view."""
        lens = self.lens.name.lower().replace("_", " ") if self.lens else repr(self.lens_letter)
        fov = f", {self.diagonal_fov_deg:.1f} deg diagonal" \
            if self.diagonal_fov_deg is not None else ""
        return f"{self.model or 'GoPro'}, {lens} lens{fov}"

    def camera(self, width: int, height: int) -> CameraModel | None:
        """The camera guessed from the lens for frames of `width` x `height` (as shown): an
        equidistant fisheye for the wide modes, a pinhole for the dewarped ones; None
        without a recorded field of view."""
        if self.diagonal_fov_deg is None:
            return None
        fisheye = self.lens.fisheye if self.lens is not None \
            else self.diagonal_fov_deg > FISHEYE_FROM_DEG
        kind = "equidistant fisheye" if fisheye else "pinhole"
        if self.lens is not None and self.lens.stretched:
            kind += "; this mode stretches the sides, which no lens model here follows"
        return CameraModel.from_diagonal_fov(
            width, height, self.diagonal_fov_deg, fisheye,
            f"guess from the recording's lens settings: {self.describe()} ({kind})")

    def missing_fov_note(self) -> str | None:
        """What to say of a wide lens the recording names without its field of view (HERO7
        and before), whose frames are then guessed as a pinhole's; None otherwise."""
        if self.diagonal_fov_deg is not None or self.lens is None or not self.lens.fisheye:
            return None
        return (f"the recording names a {self.describe()} but no field of view: far from a "
                "pinhole's; a camera file from `dashvo calibrate --model fisheye` fits it")


def read_gopro_settings(path: str | os.PathLike) -> GoProSettings | None:
    """The settings in `path`'s `moov/udta/GPMF` box, or None when the file has none (not a
    GoPro MP4, an edited copy, not a file) or they cannot be read."""
    try:
        with open(path, "rb") as f:
            data = _settings_box(f, os.fstat(f.fileno()).st_size)
        return None if data is None else parse_settings(data)
    except (OSError, FormatError, struct.error):
        return None


def parse_settings(data: bytes) -> GoProSettings | None:
    """The settings device of a `udta/GPMF` box's contents, or None without one.
    Raises FormatError on a device that is not GPMF."""
    for dev in _devices(data):
        name = dev.find("DVNM")
        if name is None or not klv.text(data, name).endswith("Global Settings"):
            continue  # "Global Settings" (MAX), "Video Global Settings" (HERO7)
        items: dict[str, klv.Klv] = {}
        for c in dev.children:  # HERO7 keeps them in a stream
            for item in c.children if c.key == "STRM" else [c]:
                items.setdefault(item.key, item)
        return _settings(data, items)
    return None


def _settings(data: bytes, items: dict[str, klv.Klv]) -> GoProSettings:
    """GoProSettings from the settings device's items by key."""

    def text(key: str) -> str:
        item = items.get(key)
        return klv.text(data, item).strip() if item is not None and item.type == "c" else ""

    letter = text("VFOV")
    lens = next((m for m in LensMode if m.value == letter), None)
    fov = None
    z = items.get("ZFOV")
    if z is not None and z.type in "fd" and z.repeat == 1:
        v = float(klv.values(data, z).ravel()[0])
        fov = v if 10.0 < v < 250.0 else None
    eis = text("EISE")
    return GoProSettings(text("MINF"), lens, letter, fov, None if not eis else eis.upper() == "Y")


def _devices(data: bytes) -> list[klv.Klv]:
    """The DEVC items at the start of `data`, as far as they parse (the box may end in
    padding that is not GPMF)."""
    out: list[klv.Klv] = []
    off = 0
    while off + 8 <= len(data):
        key, _, size, repeat = klv.HEADER.unpack_from(data, off)
        if key != b"DEVC":
            break
        end = off + 8 + size * repeat
        if end > len(data):
            raise FormatError("GoPro settings: a DEVC runs past the end of the box")
        out.extend(klv.parse(data, off, end))
        off = (end + 3) & ~3
    return out


def _settings_box(f: BinaryIO, file_size: int) -> bytes | None:
    """The contents of the first moov/udta/GPMF box (in any udta of the moov), or None."""
    for moov in _boxes(f, 0, file_size, b"moov"):
        for udta in _boxes(f, *moov, b"udta"):
            for start, end in _boxes(f, *udta, b"GPMF"):
                if end - start > MAX_SETTINGS_BYTES:
                    return None
                f.seek(start)
                return f.read(end - start)
        return None
    return None


def _boxes(f: BinaryIO, start: int, end: int, name: bytes) -> Iterator[tuple[int, int]]:
    """(first, last + 1) byte of the contents of each box `name` among the boxes in
    [start, end). Boxes are walked by their headers only (an mdat is skipped); the walk
    stops at a damaged box, as nothing after it can be trusted."""
    off = start
    while off + 8 <= end:
        f.seek(off)
        head = f.read(16)
        if len(head) < 8:
            return
        size, kind = struct.unpack(">I4s", head[:8])
        header = 8
        if size == 1:
            if len(head) < 16:
                return
            size, header = struct.unpack(">Q", head[8:16])[0], 16
        elif size == 0:
            size = end - off
        if size < header or off + size > end:
            return
        if kind == name:
            yield off + header, off + size
        off += size
