"""The throughput bench's test clips: a shared clip as it is, and upscaled to 1080p H.264 and
4K HEVC (what GoPros and dashcams record), made once with PyAV's libx264 / libx265 and cached.

    python bench/clips.py [--source gopro/max-heromode.mp4] [--cache ~/.cache/dashvo-bench]

prints the cached clips (making those that are missing). The upscaled clips carry the source's
timestamps and frame rate; the cache key holds the source's name and a hash of its bytes and
the encoder settings, so a changed source or recipe makes a new clip (not a copied one: the
shared data's files get new modification times when the folder is set up again).
"""

from __future__ import annotations

import argparse
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

DEFAULT_SOURCE = "gopro/max-heromode.mp4"
DEFAULT_CACHE = Path.home() / ".cache" / "dashvo-bench"


@dataclass(frozen=True)
class ClipRecipe:
    """An upscaled clip: output size, encoder and its options."""

    name: str
    width: int
    height: int
    codec: str
    options: tuple[tuple[str, str], ...]

    def key(self, source: Path) -> str:
        content = hashlib.sha1(source.read_bytes()).hexdigest()  # a few MB
        text = f"{source.name}:{content}:{self}"
        return hashlib.sha1(text.encode()).hexdigest()[:10]


RECIPES = (
    ClipRecipe("1080p-h264", 1920, 1080, "libx264", (("preset", "medium"), ("crf", "18"))),
    ClipRecipe("4k-hevc", 3840, 2160, "libx265",
               (("preset", "fast"), ("crf", "20"), ("x265-params", "log-level=error"))),
)


def resolve_source(source: str | Path) -> Path:
    """`source` as given if it exists, else under DASHVO_DATA."""
    p = Path(source)
    if p.exists():
        return p
    data = os.environ.get("DASHVO_DATA")
    if not data:
        raise SystemExit(f"{source} not found; set DASHVO_DATA to the shared data folder")
    return Path(data) / source


def make_clip(source: Path, recipe: ClipRecipe, cache: Path) -> Path:
    """The cached upscaled clip of `source` for `recipe`, encoded first if missing."""
    import av

    out = cache / f"{source.stem}-{recipe.name}-{recipe.key(source)}.mp4"
    if out.exists():
        return out
    cache.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".part.mp4")
    with av.open(str(source)) as inp, av.open(str(tmp), "w") as dst:
        vin = inp.streams.video[0]
        vin.thread_type = "AUTO"
        vout = dst.add_stream(recipe.codec, rate=vin.average_rate)
        vout.width, vout.height, vout.pix_fmt = recipe.width, recipe.height, "yuv420p"
        vout.time_base = vin.time_base
        vout.options = dict(recipe.options)
        for frame in inp.decode(vin):
            big = frame.reformat(recipe.width, recipe.height, "yuv420p", interpolation="BICUBIC")
            big.pts, big.time_base = frame.pts, frame.time_base
            for packet in vout.encode(big):
                dst.mux(packet)
        for packet in vout.encode(None):
            dst.mux(packet)
    tmp.rename(out)
    return out


CLIP_KEYS = ("480p", "1080p", "4k")  # the source as recorded, then RECIPES in order


def bench_clips(source: str | Path = DEFAULT_SOURCE, cache: Path = DEFAULT_CACHE,
                only: tuple[str, ...] = CLIP_KEYS) -> dict[str, tuple[str, Path]]:
    """Key (one of CLIP_KEYS) -> (name, path) of the clips the bench runs on, for the keys in
    `only`: the source, then the upscaled ones (made only when asked for)."""
    src = resolve_source(source)
    clips: dict[str, tuple[str, Path]] = {}
    if CLIP_KEYS[0] in only:
        clips[CLIP_KEYS[0]] = (f"{src.stem} (as recorded)", src)
    for key, recipe in zip(CLIP_KEYS[1:], RECIPES, strict=True):
        if key in only:
            clips[key] = (recipe.name, make_clip(src, recipe, cache))
    return clips


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", default=DEFAULT_SOURCE)
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    args = ap.parse_args()
    for name, path in bench_clips(args.source, args.cache).values():
        print(f"{name:28s} {path} ({path.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    main()
