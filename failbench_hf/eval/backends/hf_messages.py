"""Requests as the inputs of a ``transformers`` processor: chat conversations, plain prompts.

The transformers backend (:mod:`.transformers_backend`) prompts a model through its processor;
this module holds the pure functions that turn a :class:`~.base.ModelRequest` into what the
processor takes (a chat conversation for its template, or one prompt string with image tokens
for processors without one) and the metadata of each video part's decoded frames. They load no
model and import no ``transformers``, so they are tested (and read) apart from the model code.
"""

from __future__ import annotations

from typing import Any

from .base import ModelRequest
from .common import Part, iter_messages, request_error


def to_hf_messages(request: ModelRequest, video_as: str = "frames") -> list[dict[str, Any]]:
    """The request as a transformers chat conversation (a pure function).

    Images stay PIL images (``{"type": "image", "image": img}``); a video becomes one image part
    per frame, or, with ``video_as=video``, one ``{"type": "video", "video": [frames]}`` part
    holding the decoded frames (its metadata comes from :func:`video_metadata`). A video part
    without decoded frames is an error: a file path is never handed to the processor.
    """
    out: list[dict[str, Any]] = []
    for role, parts in iter_messages(request):
        content: list[dict[str, Any]] = []
        for part in parts:
            if part.kind == "text":
                content.append({"type": "text", "text": part.text})
            elif part.kind == "image":
                content.append({"type": "image", "image": part.image})
            elif not part.frames:
                raise request_error(
                    request,
                    "video part has no decoded frames; the transformers backend is shown the "
                    "frames the task sampled and never re-decodes a clip file",
                )
            elif video_as == "frames":
                content.extend({"type": "image", "image": frame} for frame in part.frames)
            else:
                content.append({"type": "video", "video": list(part.frames)})
        out.append({"role": role, "content": content})
    return out


def video_parts(request: ModelRequest) -> list[Part]:
    """The request's video parts, in the order the processor collects them."""
    return [p for _, parts in iter_messages(request) for p in parts if p.kind == "video"]


def video_metadata(part: Part) -> dict[str, Any]:
    """``transformers.video_utils.VideoMetadata`` fields for one video part's decoded frames.

    With the runner's frame positions and the stream's rate, each frame's timestamp is its real
    time in the clip (index / fps, what Qwen3-VL writes as ``<t seconds>`` and Qwen2.5-VL turns
    into its temporal position ids). Without them (a request built by hand) the frames are
    taken as consecutive at the part's ``fps``.
    """
    width, height = part.frames[0].size
    if part.frame_indices is not None and part.source_fps:
        total = part.source_frames or (max(part.frame_indices) + 1)
        return {
            "total_num_frames": total,
            "fps": part.source_fps,
            "frames_indices": list(part.frame_indices),
            "duration": total / part.source_fps,
            "width": width,
            "height": height,
        }
    n = len(part.frames)
    return {
        "total_num_frames": n,
        "fps": part.fps,
        "frames_indices": list(range(n)),
        "duration": n / part.fps if part.fps else None,
        "width": width,
        "height": height,
    }


def to_plain_prompt(request: ModelRequest, image_token: str) -> tuple[str, list[Any]]:
    """The request as one prompt string plus its images, for processors without a chat template.

    Parts are joined in order with single spaces, each image (and each video frame) standing as
    ``image_token``, which the processor expands. That is, e.g., PaliGemma / I-FailSense's
    ``<image> <image> evaluate en <task>``. Only system and user turns are allowed.
    """
    pieces: list[str] = []
    images: list[Any] = []
    for role, parts in iter_messages(request):
        if role == "assistant":
            raise request_error(request, "prompt_format=plain cannot carry assistant turns")
        for part in parts:
            if part.kind == "text":
                if part.text:
                    pieces.append(part.text)
            elif part.kind == "image":
                pieces.append(image_token)
                images.append(part.image)
            elif part.frames:
                pieces.extend([image_token] * len(part.frames))
                images.extend(part.frames)
            else:
                raise request_error(request, "prompt_format=plain needs the video's frames")
    return " ".join(pieces), images
