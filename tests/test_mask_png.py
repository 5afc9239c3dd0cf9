"""1-bit mask PNGs (vision.mask_png): read back exactly by OpenCV and Pillow, any size; and the
detection worker's check that a mask file is whole."""

from __future__ import annotations

import io
import subprocess
import sys

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from vimocap.perception.video_detect import mask_path, mask_whole, write_mask
from vimocap.vision.mask_png import PNG_SIGNATURE, encode_mask_png
from vimocap.vision.observations import read_mask


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 41).flatmap(lambda h: st.integers(1, 43).flatmap(
    lambda w: arrays(np.uint8, (h, w), elements=st.integers(0, 255)))), st.integers(0, 9))
def test_mask_png_round_trips_through_opencv_and_pillow(mask, level):
    from PIL import Image

    buf = encode_mask_png(mask, level=level)
    assert buf.startswith(PNG_SIGNATURE)
    want = (mask > 0).astype(np.uint8)
    cv = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_UNCHANGED)
    assert cv.dtype == np.uint8 and cv.shape == mask.shape
    np.testing.assert_array_equal(cv, want * 255)  # OpenCV expands 1 bit to 0/255
    with Image.open(io.BytesIO(buf)) as im:
        assert im.mode == "1" and im.size == (mask.shape[1], mask.shape[0])
        np.testing.assert_array_equal(np.asarray(im).astype(np.uint8), want)
    # the same image as OpenCV's own 8-bit PNG of it
    _ok, ref = cv2.imencode(".png", want * np.uint8(255))
    np.testing.assert_array_equal(cv2.imdecode(ref, cv2.IMREAD_UNCHANGED), cv)


def test_mask_png_reads_as_a_mask_and_is_smaller_than_an_8_bit_png(tmp_path):
    mask = np.zeros((1920, 1088), np.uint8)
    cv2.ellipse(mask, (540, 900), (180, 600), 10, 0, 360, 1, -1)
    write_mask(tmp_path, 7, mask)
    p = mask_path(tmp_path, 7)
    np.testing.assert_array_equal(read_mask(p), mask)
    _ok, ref = cv2.imencode(".png", mask * np.uint8(255), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    assert p.stat().st_size < len(ref)


def test_bad_masks_are_refused_by_the_encoder():
    with pytest.raises(ValueError, match="mask: expected a non-empty"):
        encode_mask_png(np.zeros((3, 4, 2)))
    with pytest.raises(ValueError, match="mask: expected a non-empty"):
        encode_mask_png(np.zeros((0, 4)))
    with pytest.raises(ValueError, match="level"):
        encode_mask_png(np.zeros((3, 4)), level=11)


def test_a_mask_cut_short_or_empty_is_not_whole(tmp_path):
    write_mask(tmp_path, 0, np.eye(20, dtype=np.uint8))
    p = mask_path(tmp_path, 0)
    assert mask_whole(p)
    data = p.read_bytes()
    p.write_bytes(data[:-3])  # a power cut before the last block reached the disk
    assert not mask_whole(p)
    p.write_bytes(b"")
    assert not mask_whole(p)
    p.write_bytes(b"\0" * len(data))  # allocated, never written
    assert not mask_whole(p)
    assert not mask_whole(tmp_path / "missing.png")


def test_a_detection_worker_does_not_load_the_camera_model_or_numba():
    code = ("import sys, vimocap.perception.video_detect; "
            "print(sorted(m for m in ('numba', 'scipy', 'vimocap.vision.camera', 'vimocap.session') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
