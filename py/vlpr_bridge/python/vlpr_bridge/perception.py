"""Perception on fluoroscopy-like frames, in Rust (``vlpr-perception``), with the GIL released.

:class:`Perception` holds the tracking state of one view (an anatomy seen by the renderer's camera,
toward one target): ``process(pixels, inserted_mm=..., rotation_deg=..., last_action=..., obs="route"|"local")`` detects
the wire (mask, centreline, sub-pixel tip, direction, confidence; a region around the last tip, or
the full frame when the track is lost), lifts the tip onto the vessel map (topology-tracked) and
returns the policy observation computed from it (``obs``, in the layout of the observation mode
``obs`` the policy was trained on).
:func:`preprocess_rgb` turns an RGB camera frame into the X-ray-like gray frame the detector expects.
See ``docs/perception.md``.
"""

from vlpr_bridge._native import Perception, preprocess_rgb

__all__ = ["Perception", "preprocess_rgb"]
