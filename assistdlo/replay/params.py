"""Replay parameters (section ``[replay]``).

Section dataclasses of :mod:`assistdlo.params` (base layer: this module imports only
:mod:`assistdlo.paramspec`); :func:`assistdlo.params.load_params` builds and checks them.
"""

from __future__ import annotations

from dataclasses import dataclass

from assistdlo.paramspec import P

__all__ = ["ReplayParams"]


@dataclass(frozen=True)
class ReplayParams:
    """Replay of logged trials (ROS 1 / ROS 2 bags, MCAP)."""

    tf_max_gap_s: float = P(
        0.5, "s", "ours", "TF samples further apart than this are not interpolated across",
        gt=0,
    )
    workers: int = P(1, "-", "ours", "default number of worker processes for batch replay", ge=1)
    perception_workers: int = P(
        1, "-", "ours",
        "default processes that decode and perceive one trial's frames (one camera each; 1 = in "
        "the replay process); outputs are byte-identical for any number",
        ge=1,
    )
    perception_readahead_frames: int = P(
        4, "frames", "ours",
        "frames per perception worker sent ahead of the event loop (keeps both cameras' workers "
        "busy while assistance runs; each is one encoded colour + depth image in memory)",
        ge=1,
    )
    cache_max_mb: float = P(
        2048.0, "MB", "ours",
        "size limit of the perception cache folder: after a write, the least recently used "
        "entries beyond it are removed (0 = no limit)",
        ge=0,
    )
    scene_rate_hz: float = P(
        10.0, "Hz", "ours",
        "rate of ghost-target SceneUpdates in the output MCAP: the perception rate, enough "
        "for viewing without one update per 90 Hz input",
        gt=0,
    )
    barrier_mesh_rate_hz: float = P(
        2.0, "Hz", "ours",
        "the barrier surface mesh (~1.5k vertices) is refreshed at most this often: it "
        "changes little between rope updates and dominates the output size",
        gt=0,
    )
    barrier_mesh_step_m: float = P(
        0.01, "m", "ours", "grid spacing of the barrier mesh: half the funnel width sigma",
        gt=0,
    )
    barrier_mesh_margin_m: float = P(
        0.06, "m", "ours", "the mesh covers the rope's xy bounding box plus this (3 sigma)",
        ge=0,
    )
    engaged_gap_max_s: float = P(
        0.1, "s", "ours",
        "an input interval counts towards time engaged for at most this long "
        "(the human-input timeout), so a logging gap adds nothing",
        gt=0,
    )
    record_width_px: int = P(
        320, "px", "ours",
        "image width of `sim record` trials: a quarter of the pixels of 640x360 keeps the "
        "bundled sample under 5 MB and replay fast",
        ge=1,
    )
    record_height_px: int = P(180, "px", "ours", "image height of `sim record` trials (16:9)", ge=1)
    record_jpeg_quality: int = P(
        90, "-", "ours",
        "JPEG quality of recorded colour (CompressedImage): ~10 kB per 320x180 frame; "
        "PNG of the textured table is 10x larger",
        ge=0, le=100,
    )
    record_duration_s: float = P(
        4.0, "s", "ours", "default length of a `sim record` trial: approach, grasp and lift",
        gt=0,
    )
    record_hand_noise_m: float = P(
        0.0005, "m", "ours",
        "std of the scripted operator's hand tremor added to each VR sample (seeded)",
        ge=0,
    )
    stamp_max_offset_s: float = P(
        5.0, "s", "ours",
        "a header stamp further than this outside the log's time range is unusable and the "
        "receive time is used (a warning); sensor latency is milliseconds, clock offsets hours",
        gt=0,
    )
    stale_temp_age_s: float = P(
        3600.0, "s", "ours",
        "a batch removes its temporaries older than this at start (any age while it holds the "
        "output folder's lock); a live trial's temporary is seconds old",
        ge=0,
    )
    images_jpeg_quality: int = P(
        80, "-", "ours",
        "JPEG quality of the colour frames `replay --images` adds to the output MCAP (enough to "
        "judge the segmentation in Foxglove at a fraction of the raw size)",
        ge=0, le=100,
    )
