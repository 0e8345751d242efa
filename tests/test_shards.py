"""Shards: schema, writer, reader (every model's channels), checks, inspector, errors."""

import re

import h5py
import numpy as np
import pytest
import torch

from nbv.app.inspect import main as inspect_main
from nbv.common.names import MODEL_INPUTS
from nbv.history.utility import triangle_masks
from nbv.learn.inputs import ShardDataset, n_channels
from nbv.learn.shards import (
    ATTRS,
    DESIGN_ATTRS,
    SCHEMA,
    SHARD_SCHEMA,
    ShardError,
    check_shard,
    read_shard,
    write_shard,
)

from .conftest import ROOT
from .fixtures_samples import build_small_dataset

DOC = ROOT / "docs" / "dataset-schema.md"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """(out_dir, manifest) of a small synthetic dataset."""
    _, out, manifest = build_small_dataset(tmp_path_factory.mktemp("shards"))
    return out, manifest


@pytest.fixture
def shard(dataset, tmp_path):
    """A private copy of the first train shard, free to damage."""
    import shutil

    out, manifest = dataset
    dst = tmp_path / "shard_00000.h5"
    shutil.copy(out / manifest["shards"]["train"][0], dst)
    return dst


# --------------------------------------------------------------------------- #
# Writer
# --------------------------------------------------------------------------- #
def test_round_trip_chunked_compressed_checksummed(shard):
    a, attrs = read_shard(shard)
    assert attrs["schema"] == SHARD_SCHEMA and attrs["n_samples"] == len(a["label"]) == 100
    with h5py.File(shard) as f:
        for k, fld in SCHEMA.items():
            ds = f[k]
            assert ds.dtype == fld.dtype and ds.shape == (100, *fld.shape), k
            assert ds.chunks is not None and ds.compression == "gzip" and ds.fletcher32, k
    again = shard.parent / "again.h5"
    write_shard(again, a, {k: v for k, v in attrs.items()
                           if k not in ("schema", "n_samples", "code_version")})
    b, battrs = read_shard(again)
    assert battrs == attrs
    for k in SCHEMA:
        np.testing.assert_array_equal(a[k], b[k])


def test_atomic_write_leaves_nothing_on_failure(shard, monkeypatch):
    a, attrs = read_shard(shard)
    attrs = {k: v for k, v in attrs.items() if k not in ("schema", "n_samples", "code_version")}
    real = h5py.Group.create_dataset
    calls = []

    def failing(self, *args, **kwargs):
        calls.append(args[0])
        if len(calls) == 4:
            raise OSError("disk full (simulated)")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", failing)
    target = shard.parent / "new" / "shard.h5"
    with pytest.raises(OSError, match="simulated"):
        write_shard(target, a, attrs)
    assert len(calls) == 4  # it failed part-way through writing
    assert not target.exists()
    assert list(target.parent.iterdir()) == []  # no partial or temporary file


# --------------------------------------------------------------------------- #
# Reader
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("model", ["CNNDepth", "CNNUtility", "CNN2D", "CNN2DScaled", "CNN4D",
                                   "CNN5D", "MLP5D"])
def test_reader_builds_each_models_channels(dataset, model):
    out, manifest = dataset
    paths = [out / p for p in manifest["shards"]["val"]]
    ds = ShardDataset(paths, model, depth_max_m=5.5)
    raw = {k: np.concatenate([read_shard(p)[0][k] for p in paths]) for k in SCHEMA}
    assert len(ds) == len(raw["label"]) and ds.n_channels == n_channels(model)
    tri = triangle_masks(64, 64)
    expect_of = {"depth": lambda i: [raw["depth"][i] / 5.5],
                 "scaled_depth": lambda i: [raw["scaled_depth"][i] / 5.5],
                 "utility": lambda i: [raw["utility"][i]],
                 "utility4": lambda i: [np.where(tri[k], raw["utility"][i], 0) for k in range(4)]}
    for i in (0, 7, len(ds) - 1):
        x, y = ds[i]
        assert x.dtype == torch.float32 and x.shape == (ds.n_channels, 64, 64)
        assert y.dtype == torch.int64 and int(y) == raw["label"][i]
        expect = np.stack(sum((expect_of[c](i) for c in MODEL_INPUTS[model]), []))
        np.testing.assert_allclose(x.numpy(), expect, rtol=1e-6, atol=1e-7)


def test_cnn4d_channels_are_the_triangles(dataset):
    out, manifest = dataset
    ds = ShardDataset(out / "train", "CNN4D", 5.5)
    x, _ = ds.batch(np.arange(20))
    tri = torch.from_numpy(np.array(triangle_masks(64, 64)))
    for k in range(4):
        assert torch.all(x[:, k][:, ~tri[k]] == 0)  # zero outside its triangle
    # The four triangles together give back the utility input (diagonals counted twice).
    u = torch.from_numpy(np.concatenate([read_shard(out / p)[0]["utility"]
                                         for p in manifest["shards"]["train"]])[:20])
    overlap = tri.sum(0).float()
    torch.testing.assert_close(x.sum(1), u * overlap)


def test_batch_path_equals_item_path_and_dataloader(dataset):
    out, _ = dataset
    ds = ShardDataset(out / "train", "CNN5D", 5.5)
    idx = np.array([5, 0, 99, 3, len(ds) - 1, 42])
    xb, yb = ds.batch(idx)
    for j, i in enumerate(idx):
        x, y = ds[int(i)]
        torch.testing.assert_close(xb[j], x, rtol=0, atol=0)
        assert int(yb[j]) == int(y)
    loader = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=False)
    x0, y0 = next(iter(loader))
    torch.testing.assert_close(x0, ds.batch(np.arange(16))[0], rtol=0, atol=0)
    assert x0.shape == (16, 5, 64, 64) and y0.dtype == torch.int64
    batches = list(ds.iter_batches(64, np.random.default_rng(0)))
    assert sum(len(b[1]) for b in batches) == len(ds)
    assert np.bincount(torch.cat([b[1] for b in batches]).numpy(), minlength=4).tolist() == \
        ds.class_counts().tolist()


def test_reader_reads_several_shards_and_folders(dataset):
    out, manifest = dataset
    ds = ShardDataset(out / "train", "CNNDepth", 5.5)
    assert len(ds) == manifest["counts"]["train"]["total"]
    assert ds.class_counts().tolist() == [manifest["counts"]["train"][d]
                                          for d in ("up", "down", "left", "right")]
    assert set(ds.rooms) <= {"room_a", "room_b", "room_c"}
    assert "utility" not in ds._images  # only what the model reads is loaded


def test_unknown_model(dataset):
    out, _ = dataset
    with pytest.raises(ShardError, match="unknown model 'CNN3D'"):
        ShardDataset(out / "train", "CNN3D", 5.5)


# --------------------------------------------------------------------------- #
# Damaged shards: clear errors naming the file, from the reader and the inspector
# --------------------------------------------------------------------------- #
def _truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _corrupt(path):
    with h5py.File(path) as f:  # overwrite bytes inside a chunk of depth data
        info = f["depth"].id.get_chunk_info(0)
    with open(path, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(b"\xde\xad\xbe\xef" * 16)


def _other_schema(path):
    with h5py.File(path, "r+") as f:
        f.attrs["schema"] = "nbv-shard/0"


def _not_hdf5(path):
    path.write_text("this is not a shard\n")


@pytest.mark.parametrize("damage, what", [(_truncate, "truncated"), (_corrupt, "a checksum failed"),
                                          (_other_schema, "schema 'nbv-shard/0'"),
                                          (_not_hdf5, "not a readable HDF5 file")])
def test_damaged_shard_errors_name_the_file(shard, damage, what, capsys):
    damage(shard)
    for load in (lambda: ShardDataset(shard, "CNNDepth", 5.5), lambda: read_shard(shard)):
        with pytest.raises(ShardError) as info:
            load()
        assert str(shard) in str(info.value) and what in str(info.value)
    problems = check_shard(shard)
    assert problems and what in problems[0]
    assert inspect_main([str(shard), "--check"]) == 1
    err = capsys.readouterr().err
    assert str(shard) in err and what in err and "Traceback" not in err


def test_missing_shard(tmp_path, capsys):
    with pytest.raises(ShardError, match="shard not found"):
        ShardDataset(tmp_path / "nope.h5", "CNN2D", 5.5)
    assert inspect_main([str(tmp_path / "nope.h5")]) == 1
    assert "nope.h5: shard not found" in capsys.readouterr().err


# --------------------------------------------------------------------------- #
# Checks and inspector
# --------------------------------------------------------------------------- #
def test_valid_shard_passes_and_inspector_reports(shard, tmp_path, capsys):
    assert check_shard(shard) == []
    png = tmp_path / "montage.png"
    assert inspect_main([str(shard), "--check", "--png", str(png), "--samples", "4"]) == 0
    out = capsys.readouterr().out
    a, attrs = read_shard(shard, ["label"])
    counts = np.bincount(a["label"], minlength=4)
    assert f"up {counts[0]} (" in out and f"right {counts[3]} (" in out
    assert "rooms:" in out and "levels:" in out and "views:" in out
    assert f"params_hash   {attrs['params_hash']}" in out and "check: ok" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("key, index, value, first", [
    ("label", 3, 7, "label: 1 sample(s) outside 0..3 (first: sample 3, value 7)"),
    ("utility", (5, 10, 10), 1.5, "utility: 1 sample(s) outside [0, 1] (first: sample 5, "
                                  "value 1.5)"),
    ("depth", (2, 0, 0), np.nan, "depth: 1 sample(s) not finite"),
    ("depth", (2, 0, 0), 9.0, "depth: 1 sample(s) outside [0, 5.5] m"),
    ("room", 1, 9, "room: 1 sample(s) outside 0..2"),
    ("history", None, None, "history: 1 sample(s) not -1 padded"),
    ("n_tied", 6, 3, "n_tied: 1 sample(s) not the number of best directions"),
    ("label", None, None, "label: 1 sample(s) not a direction of best gain"),
])
def test_check_names_the_first_bad_value(shard, key, index, value, first, capsys):
    with h5py.File(shard, "r+") as f:
        if key == "history":  # a partial history gets an unused id after its -1 padding
            h, view = f["history"][()], f["view"][()]
            i = int(np.flatnonzero((h[:, 0] >= 0) & (h[:, -1] < 0))[0])
            h[i, -1] = next(v for v in range(12) if v != view[i] and v not in h[i])
            f["history"][...] = h
        elif index is None:  # a label in 0..3 that is not a best direction
            label, tied = f["label"][()], f["n_tied"][()]
            i = int(np.flatnonzero(tied == 1)[0])
            label[i] = (label[i] + 1) % 4
            f["label"][...] = label
        else:
            d = f[key][()]
            d[index] = value
            f[key][...] = d
    problems = check_shard(shard)
    assert problems and problems[0].startswith(first), problems
    assert inspect_main([str(shard), "--check"]) == 1
    err = capsys.readouterr().err
    assert str(shard) in err and first in err


def test_check_catches_structure_problems(shard):
    with h5py.File(shard, "r+") as f:
        del f["gains"]
    assert check_shard(shard)[0] == "array 'gains' missing"


# --------------------------------------------------------------------------- #
# Documentation
# --------------------------------------------------------------------------- #
def _doc_rows():
    rows = {}
    for line in DOC.read_text().splitlines():
        m = re.match(r"^\|\s*`([a-z_0-9]+)`\s*\|(.*)\|\s*$", line)
        if m:
            rows[m.group(1)] = [c.strip() for c in m.group(2).split("|")]
    return rows


def test_docs_cover_every_key_and_attribute(shard):
    rows = _doc_rows()
    with h5py.File(shard) as f:
        keys, attrs = list(f), list(f.attrs)
    assert set(keys) == set(SCHEMA) and set(attrs) == set(ATTRS)
    for k in keys:  # every array the writer emits: documented with its shape, dtype, unit
        assert k in rows, f"{k} not documented in {DOC}"
        fld = SCHEMA[k]
        shape, dtype, unit = rows[k][:3]
        norm = lambda t: t.replace(" ", "").replace(",)", ")")  # noqa: E731 "(N,)" = "(N)"
        assert norm(shape) == norm(f"({', '.join(['N', *map(str, fld.shape)])})"), (k, shape)
        assert dtype == np.dtype(fld.dtype).name, (k, dtype)
        assert unit == fld.unit, (k, unit)
    for a in [*attrs, *DESIGN_ATTRS]:  # every attribute the writer emits, or may
        assert a in rows, f"attribute {a} not documented in {DOC}"
    assert SHARD_SCHEMA in DOC.read_text()


def test_importing_the_schema_needs_no_torch():
    # the dataset stage, the inspector and the input recipes must not pay for torch
    # (a ShardDataset's tensors import it when asked for).
    import subprocess
    import sys

    code = ("import sys, nbv.common.config, nbv.learn.dataset, nbv.learn.shards, nbv.learn.inputs, "
            "nbv.app.inspect; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
