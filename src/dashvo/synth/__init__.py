"""Synthetic drives with exact poses: a CPU renderer for a camera moving along a textured road.

`dashvo.synth.generate.synthesize` writes a KITTI-style sequence (or an MP4) with poses.
"""
