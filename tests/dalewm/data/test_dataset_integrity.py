"""Dataset integrity: a missing chunk is refused instead of read as zeros, a corrupt chunk is one
InputError, changed data fails the fingerprint, and an intact dataset reads back bit for bit."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
import zarr

from dalewm.data.dataset import (CHUNK_CHECKSUMS, EPISODE_ARRAYS, STEP_ARRAYS, DatasetWriter, EpisodeRecord,
                                 open_dataset)
from dalewm.errors import InputError

RES = 64  # frames big enough that the pixel array spans several chunks
LENGTHS = (120, 130, 150)


def _episodes(black: int | None = None) -> list[EpisodeRecord]:
    rng = np.random.default_rng(0)
    out = []
    for e, n in enumerate(LENGTHS):
        action = rng.normal(size=(n, 2))
        action[-1] = np.nan
        pixels = rng.integers(0, 256, (n, RES, RES, 3), dtype=np.uint8)
        if e == black:
            pixels[:] = 0
        out.append(EpisodeRecord(pixels, action, rng.normal(size=(n, 3)), rng.normal(size=(n, 2)), success=0))
    return out


def _write(path, episodes) -> None:
    w = DatasetWriter(path)
    for ep in episodes:
        w.append(ep)
    w.commit({"task": "tworoom", "policy": "expert", "seed": 0, "resolution": RES, "code_version": "test"})


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A committed dataset and the episodes written into it (copy it before damaging it); the last
    episode's frames are all black, so the last pixel chunk holds only the fill value."""
    path = tmp_path_factory.mktemp("integrity") / "ds"
    episodes = _episodes(black=len(LENGTHS) - 1)
    _write(path, episodes)
    return path, episodes


@pytest.fixture
def copy(written, tmp_path):
    shutil.copytree(written[0], tmp_path / "ds")
    return tmp_path / "ds"


def _chunk_file(path, name: str, index: int):
    array = zarr.open_group(str(path), mode="r")[name]
    assert array.nchunks > index
    position = (index,) + (0,) * (array.ndim - 1)
    return path / name / array.metadata.encode_chunk_key(position)


def test_an_intact_dataset_reads_back_bit_identical_with_every_chunk_stored(written):
    path, episodes = written
    group = zarr.open_group(str(path), mode="r")
    assert group["pixels"].nchunks > 1
    for name in (*STEP_ARRAYS, *EPISODE_ARRAYS):  # all-zero chunks too (black frames, episode_success)
        assert group[name].nchunks_initialized == group[name].nchunks, name
    assert group.attrs["chunk_checksums"] == CHUNK_CHECKSUMS
    ds = open_dataset(path)
    np.testing.assert_array_equal(ds.pixels, np.concatenate([ep.pixels for ep in episodes]))
    np.testing.assert_array_equal(ds.frames(np.array([399, 0, 341])), ds.pixels[[399, 0, 341]])
    np.testing.assert_array_equal(ds.state, np.concatenate([ep.state for ep in episodes]))
    np.testing.assert_array_equal(ds.action, np.concatenate([ep.action.astype(np.float32) for ep in episodes]))


def test_a_deleted_pixel_chunk_is_refused_not_read_as_zeros(copy):
    _chunk_file(copy, "pixels", 0).unlink()
    assert not np.asarray(zarr.open_group(str(copy), mode="r")["pixels"][0]).any()  # what zarr alone returns
    with pytest.raises(InputError) as err:
        open_dataset(copy)
    assert err.value.field == "pixels" and "missing" in err.value.reason and str(copy) in str(err.value)


def test_a_deleted_chunk_of_an_all_zero_array_is_refused(copy):
    _chunk_file(copy, "episode_success", 0).unlink()
    with pytest.raises(InputError) as err:
        open_dataset(copy)
    assert err.value.field == "episode_success"


def test_a_garbage_pixel_chunk_is_an_input_error_when_read(copy):
    _chunk_file(copy, "pixels", 0).write_bytes(os.urandom(4096))
    ds = open_dataset(copy)  # pixels are read lazily
    with pytest.raises(InputError) as err:
        ds.frames(np.array([3, 5]))
    assert err.value.field == "pixels" and "corrupt" in err.value.reason and "\n" not in str(err.value)
    with pytest.raises(InputError, match="corrupt"):
        _ = ds.pixels


def test_a_garbage_state_chunk_is_an_input_error_on_open(copy):
    _chunk_file(copy, "state", 0).write_bytes(b"\x00garbage" * 9)
    with pytest.raises(InputError) as err:
        open_dataset(copy)
    assert err.value.field == "state" and "corrupt" in err.value.reason


def test_one_flipped_bit_in_a_pixel_chunk_is_refused(copy):
    chunk = _chunk_file(copy, "pixels", 1)
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x10
    chunk.write_bytes(bytes(data))
    with pytest.raises(InputError, match="corrupt"):
        open_dataset(copy).frames(np.array([350]))


def _legacy_copy(src, out):
    """The same data as written before chunk checksums: zarr's default codecs, all-zero chunks not stored."""
    source = zarr.open_group(str(src), mode="r")
    group = zarr.open_group(str(out), mode="w")
    for name, dims in {**STEP_ARRAYS, **EPISODE_ARRAYS}.items():
        a = source[name]
        group.create_array(name, data=np.asarray(a[:]), chunks=a.chunks, dimension_names=dims, fill_value=0,
                           config={"write_empty_chunks": False})
    group.attrs.update({k: v for k, v in source.attrs.items() if k != "chunk_checksums"})
    return out


def test_a_dataset_from_before_chunk_checksums_still_opens_and_is_checked(tmp_path):
    _write(tmp_path / "new", _episodes())
    legacy = _legacy_copy(tmp_path / "new", tmp_path / "legacy")
    assert zarr.open_group(str(legacy), mode="r")["episode_success"].nchunks_initialized == 0  # all zero: skipped
    ds = open_dataset(legacy)
    assert ds.episode_success.tolist() == [0] * len(LENGTHS)
    np.testing.assert_array_equal(ds.pixels, open_dataset(tmp_path / "new").pixels)  # the fingerprint matches
    _chunk_file(legacy, "pixels", 0).unlink()
    with pytest.raises(InputError, match="pixels: the chunk of rows 0 to 340 .1 of 2. is missing"):
        open_dataset(legacy)


def test_data_changed_without_chunk_checksums_fails_the_fingerprint_when_all_pixels_are_read(tmp_path):
    """Without chunk checksums a changed byte decodes silently; reading every frame rechecks the fingerprint."""
    _write(tmp_path / "new", _episodes())
    legacy = _legacy_copy(tmp_path / "new", tmp_path / "legacy")
    zarr.open_group(str(legacy), mode="r+")["pixels"][10, 0, 0, 0] ^= 1
    ds = open_dataset(legacy)
    with pytest.raises(InputError) as err:
        _ = ds.pixels
    assert err.value.field == "fingerprint" and ds.attrs["fingerprint"] in err.value.reason
