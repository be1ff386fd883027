"""I/O stage: every file rainify reads or writes, behind a small interface.

* Frames: :func:`open_source` -> :class:`FrameSource` (video via PyAV, image sequences
  and stills via OpenImageIO), :func:`open_sink` -> :class:`FrameSink`; frames are
  (H, W, 3) float32 scene-linear, decoded from / encoded to their transfer function.
* Stills: :func:`read_image`, :func:`read_image_raw`, :func:`write_image`,
  :func:`write_exr_layers` (Nuke layer names), all writes atomic.
* Scene inputs: :func:`read_depth` -> :class:`DepthSource`, :func:`read_mask_labels`,
  :func:`read_mask_rgb`, :func:`open_mask` -> :class:`MaskSource` (one mask or one per frame),
  :func:`read_envmap`, :func:`estimate_envmap`.
* Transfer functions: :func:`srgb_to_linear`, :func:`linear_to_srgb`,
  :func:`rec709_to_linear`, :func:`linear_to_rec709`.

User errors raise :class:`compositor.errors.InputError` (naming the file) or
:class:`compositor.errors.SettingsError`.
"""

from ._depth import (
    DEPTH_KINDS,
    HOLE_MODES,
    DepthSource,
    check_depth_kind_settings,
    disparity_to_planar,
    inverse_range_to_planar,
    inverse_to_planar,
    load_depth_values,
    mark_holes,
    radial_to_planar,
    read_depth,
    resize_depth_nearest,
)
from ._envmap import estimate_envmap, read_envmap
from ._frames import FrameSink, FrameSource, fps_fraction, is_image_path, open_sink, open_source
from ._holes import fill_depth_holes
from ._images import (
    ImageInfo,
    image_info,
    read_image,
    read_image_raw,
    write_exr_layers,
    write_image,
)
from ._masks import MaskSource, open_mask, read_mask_labels, read_mask_rgb
from ._patterns import SequencePattern, is_pattern, parse_pattern
from ._sequence import ImageSequenceSink, ImageSequenceSource, find_sequence
from ._transfer import (
    TRANSFERS,
    linear_to_rec709,
    linear_to_srgb,
    rec709_to_linear,
    srgb_to_linear,
)
from ._video import VideoSink, VideoSource, audio_span_s, choose_pix_fmt

__all__ = [
    "DEPTH_KINDS",
    "HOLE_MODES",
    "TRANSFERS",
    "DepthSource",
    "FrameSink",
    "FrameSource",
    "ImageInfo",
    "ImageSequenceSink",
    "ImageSequenceSource",
    "MaskSource",
    "SequencePattern",
    "VideoSink",
    "VideoSource",
    "audio_span_s",
    "check_depth_kind_settings",
    "choose_pix_fmt",
    "disparity_to_planar",
    "estimate_envmap",
    "fill_depth_holes",
    "find_sequence",
    "fps_fraction",
    "image_info",
    "inverse_range_to_planar",
    "inverse_to_planar",
    "is_image_path",
    "is_pattern",
    "linear_to_rec709",
    "linear_to_srgb",
    "load_depth_values",
    "mark_holes",
    "open_mask",
    "open_sink",
    "open_source",
    "parse_pattern",
    "radial_to_planar",
    "read_depth",
    "read_envmap",
    "read_image",
    "read_image_raw",
    "read_mask_labels",
    "read_mask_rgb",
    "resize_depth_nearest",
    "rec709_to_linear",
    "srgb_to_linear",
    "write_exr_layers",
    "write_image",
]
