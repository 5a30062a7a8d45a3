"""Image codecs for arrays on the wire: PNG (lossless) and JPEG (lossy), through OpenCV.

A frame from the network is checked before OpenCV decodes it: the container's signature,
then the width, height and channels its header declares against the shape the message
declares, so a hostile header can never make the decoder allocate a huge image. Anything
wrong raises `ImageError`, which the wire codec turns into `WireError("bad_image")`.

OpenCV orders colour channels BGR; these functions take and give RGB (or one channel).
OpenCV is imported on first use, so a process that never meets an image codec (the
learner of a CartPole run, say) never pays its import.
"""

from __future__ import annotations

import struct
from functools import cache
from typing import Any

import numpy as np

PNG, JPEG = "png", "jpeg"
CODECS = (PNG, JPEG)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# zlib level 1, run-length strategy, the "up" filter. On the learned depth of the test split
# (bench/bench_codecs.py, shared machine): 231 µs to encode a frame instead of 506, 211 to
# decode instead of 273, 3.6 KB instead of 4.2 KB, against OpenCV's default (level 1,
# adaptive filters); trying every filter on each row saved 11 % more at 2.6× the encode CPU.
PNG_LEVEL = 1
PNG_COLOUR_TYPES = {1: 0, 3: 2}  # channels → PNG colour type (grey, RGB), 8 bits each
DEFAULT_JPEG_QUALITY = 90  # depth test split: Abs Rel +0.00001 against raw (bench_codecs.py)
JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
JPEG_STANDALONE = {0x01, *range(0xD0, 0xD8)}  # markers without a length field


class ImageError(ValueError):
    """Image bytes that are not what the message says they are."""


@cache
def _cv2() -> Any:
    import cv2

    cv2.setNumThreads(1)  # one frame at a time on a shared CPU: threads only add overhead
    log = cv2.utils.logging
    log.setLogLevel(log.LOG_LEVEL_ERROR)  # a bad frame from the network is counted, not logged
    return cv2


def _channels(shape: tuple[int, ...]) -> int:
    if len(shape) == 2:
        return 1
    if len(shape) == 3 and shape[2] == 3:
        return 3
    raise ImageError(f"an image is [H, W] or [H, W, 3], not {list(shape)}")


def encode(frame: np.ndarray, codec: str, quality: int = 90) -> bytes:
    """uint8 [H, W] or [H, W, 3] RGB → PNG or JPEG bytes (`quality` 1..100: JPEG only)."""
    a = np.asarray(frame)
    if a.dtype != np.uint8:
        raise ValueError(f"only uint8 images are encoded, got {a.dtype}")
    channels = _channels(a.shape)
    cv2 = _cv2()
    if channels == 3:
        a = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2BGR)
    if codec == PNG:
        params = [
            *(cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL),
            *(cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE),
            *(cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP),
        ]
        ok, buf = cv2.imencode(".png", a, params)
    elif codec == JPEG:
        if not 1 <= quality <= 100:
            raise ValueError(f"JPEG quality must be 1..100, got {quality}")
        ok, buf = cv2.imencode(".jpg", a, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    else:
        raise ValueError(f"unknown image codec {codec!r}: one of {', '.join(CODECS)}")
    if not ok:
        raise ValueError(f"OpenCV could not encode a {list(a.shape)} image as {codec}")
    return buf.tobytes()


def decode(data: bytes, codec: str, shape: tuple[int, ...]) -> np.ndarray:
    """PNG or JPEG bytes → uint8 array of exactly `shape` ([H, W] or [H, W, 3] RGB)."""
    channels = _channels(shape)
    if codec == PNG:
        _check_png_header(data, shape[0], shape[1], channels)
    elif codec == JPEG:
        _check_jpeg_header(data, shape[0], shape[1], channels)
    else:
        raise ImageError(f"unknown image codec {codec!r}")
    cv2 = _cv2()
    flag = cv2.IMREAD_GRAYSCALE if channels == 1 else cv2.IMREAD_COLOR
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if img is None:
        raise ImageError(f"{codec} data does not decode")
    if img.dtype != np.uint8 or img.shape != tuple(shape):
        raise ImageError(f"{codec} decodes to {img.dtype} {list(img.shape)}, not {list(shape)}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if channels == 3 else img


def _check_png_header(data: bytes, h: int, w: int, channels: int) -> None:
    """Signature, then IHDR (the first chunk): width, height, 8 bits, grey or RGB."""
    if len(data) < 33 or not data.startswith(PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise ImageError("not a PNG (signature or IHDR missing)")
    width, height, depth, colour = struct.unpack(">IIBB", data[16:26])
    want = PNG_COLOUR_TYPES[channels]
    if (width, height, depth, colour) != (w, h, 8, want):
        raise ImageError(
            f"PNG header says {width}×{height}, {depth} bits, colour type {colour}; "
            f"expected {w}×{h}, 8 bits, colour type {want}"
        )


def _check_jpeg_header(data: bytes, h: int, w: int, channels: int) -> None:
    """SOI, then the segments up to the first frame header (SOF): its size and components."""
    if not data.startswith(b"\xff\xd8"):
        raise ImageError("not a JPEG (no SOI marker)")
    i = 2
    while i + 4 <= len(data):
        if data[i] != 0xFF:
            raise ImageError(f"JPEG segment without a marker at byte {i}")
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in JPEG_STANDALONE:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in JPEG_SOF:
            if length < 8 or i + 10 > len(data):
                raise ImageError("truncated JPEG frame header")
            height, width, comps = struct.unpack(">HHB", data[i + 5 : i + 10])
            if (height, width, comps) != (h, w, channels):
                raise ImageError(
                    f"JPEG header says {width}×{height} with {comps} components; "
                    f"expected {w}×{h} with {channels}"
                )
            return
        if marker == 0xDA or length < 2:  # scan data before any frame header
            break
        i += 2 + length
    raise ImageError("JPEG without a frame header")
