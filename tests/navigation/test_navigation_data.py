"""Own maps and demonstrated paths: the on-disk format, its readers and writer, building from Python."""

from __future__ import annotations

import re

import numpy as np
import pytest

from deepirl.errors import InputError
from deepirl.navigation.data import Dataset, dataset_from_arrays
from deepirl.navigation.demo_paths import DemoPath, fill_line
from deepirl.navigation.datadir import load_dataset, write_dataset
from deepirl.navigation.maps import load_map, map_transform, xy_to_cell
from deepirl.planning.goal.grid_moves import are_neighbours


def _features(h, w, c=2, seed=0, dtype=np.float32):
    return np.random.default_rng(seed).random((h, w, c)).astype(dtype)


def _make_dir(root, maps, rows, header="path,map,row,col", channels=None):
    """A data directory: ``maps`` name.ext -> array (saved by extension), ``rows`` csv lines after the header."""
    (root / "maps").mkdir(parents=True)
    for file, arr in maps.items():
        if file.endswith(".npy"):
            np.save(root / "maps" / file, arr)
        elif file.endswith(".npz"):
            np.savez(root / "maps" / file, features=arr)
        else:
            raise AssertionError(file)
    (root / "paths.csv").write_text("\n".join([header, *rows]) + "\n")
    if channels is not None:
        (root / "channels.txt").write_text("\n".join(channels) + "\n")
    return root


def _rows(name, map_name, cells):
    return [f"{name},{map_name},{r},{c}" for r, c in cells]


def _good_dir(root):
    return _make_dir(
        root,
        {"a.npy": _features(4, 5), "b.npz": _features(3, 6, seed=1)},
        _rows("p1", "a", [(0, 0), (1, 1), (1, 2)]) + _rows("p2", "b", [(2, 5), (2, 4)]),
    )


# --------------------------------------------------------------------------------------------- basics


def test_load_dataset_reads_maps_paths_and_lines(tmp_path):
    ds = load_dataset(_good_dir(tmp_path))
    assert list(ds.maps) == ["a", "b"]
    np.testing.assert_array_equal(ds.maps["a"], _features(4, 5))
    np.testing.assert_array_equal(ds.maps["b"], _features(3, 6, seed=1))
    assert ds.num_channels == 2 and ds.channels == ("channel 0", "channel 1")
    p1, p2 = ds.paths
    assert (p1.name, p1.map, p1.line, p1.start, p1.goal, p1.num_moves) == ("p1", "a", 2, (0, 0), (1, 2), 2)
    assert (p2.name, p2.map, p2.line, p2.start, p2.goal, p2.num_moves) == ("p2", "b", 5, (2, 5), (2, 4), 1)
    assert p1.cells.dtype == np.int64 and p1.cells.shape == (3, 2)
    assert ds.paths_on("b") == (p2,)
    assert ds.repairs == {"gaps_filled": 0, "cells_added": 0, "repeats_dropped": 0}
    assert ds.summary() == "2 maps (3x6 to 4x5, 2 channels), 2 paths, 3 moves"


def test_round_trip_write_then_load_is_equal(tmp_path):
    maps = {"m1": _features(4, 4, 3), "m2": _features(2, 7, 3, seed=2, dtype=np.float64)}
    paths = {"walk, one": ("m1", [(0, 0), (1, 1), (2, 1)]), "7": ("m2", [(1, 6), (0, 5), (0, 4)])}
    ds = dataset_from_arrays(maps, paths, channels=["slope", "water", "road"], connectivity=8)
    write_dataset(tmp_path / "d", ds)
    back = load_dataset(tmp_path / "d")
    assert back == ds
    assert back.maps["m2"].dtype == np.float64 and back.maps["m1"].dtype == np.float32
    assert [p.name for p in back.paths] == ["walk, one", "7"]
    assert back.channels == ("slope", "water", "road")
    assert (tmp_path / "d" / "paths.csv").read_text().splitlines()[0] == "path,map,row,col"
    # Equality really compares: a changed cell makes them differ.
    other = dataset_from_arrays(maps, {"walk, one": ("m1", [(0, 0), (1, 1), (2, 2)]), "7": paths["7"]},
                                channels=["slope", "water", "road"])
    assert back != other


def test_write_refuses_non_empty_directory_unless_overwrite(tmp_path):
    ds = dataset_from_arrays({"a": _features(3, 3)}, [("a", [(0, 0), (0, 1)])])
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "notes.txt").write_text("x")
    with pytest.raises(InputError, match=r"d: directory exists and is not empty.*overwrite"):
        write_dataset(tmp_path / "d", ds)
    # Overwrite replaces old maps, so none of the older data stays behind.
    np.save(tmp_path / "d" / "notes.npy", np.zeros((1, 1)))
    (tmp_path / "d" / "maps").mkdir()
    np.save(tmp_path / "d" / "maps" / "old.npy", np.zeros((3, 3, 2)))
    write_dataset(tmp_path / "d", ds, overwrite=True)
    assert load_dataset(tmp_path / "d") == ds


def test_dataset_from_arrays_sequence_names_and_2d_maps():
    ds = dataset_from_arrays({"g": np.arange(12.0).reshape(3, 4)}, [("g", [(0, 0), (0, 1)]), ("g", [(2, 3), (1, 3)])])
    assert [p.name for p in ds.paths] == ["0", "1"] and all(p.line is None for p in ds.paths)
    assert ds.maps["g"].shape == (3, 4, 1) and ds.maps["g"].dtype == np.float64
    assert dataset_from_arrays({"g": np.ones((2, 2), np.int32)}, [("g", [(0, 0), (1, 1)])]).maps["g"].dtype == np.float32
    assert ds.summary() == "1 map (3x4, 1 channel), 2 paths, 2 moves"
    assert repr(ds) == "Dataset(1 map (3x4, 1 channel), 2 paths, 2 moves, connectivity=8)"


def test_held_arrays_are_read_only_copies():
    raw = _features(3, 3)
    ds = dataset_from_arrays({"a": raw}, [("a", [(0, 0), (0, 1)])])
    raw[0, 0, 0] = 99.0
    assert ds.maps["a"][0, 0, 0] != 99.0
    with pytest.raises(ValueError):
        ds.maps["a"][0, 0, 0] = 1.0
    with pytest.raises(ValueError):
        ds.paths[0].cells[0, 0] = 1


# -------------------------------------------------------------------------------------------- readers


def test_npy_and_npz_readers(tmp_path):
    arr = _features(3, 4, 2)
    np.save(tmp_path / "x.npy", arr)
    np.savez(tmp_path / "y.npz", features=arr)
    np.save(tmp_path / "flat.npy", arr[:, :, 0])
    np.testing.assert_array_equal(load_map(tmp_path / "x.npy"), arr)
    np.testing.assert_array_equal(load_map(tmp_path / "y.npz"), arr)
    flat = load_map(tmp_path / "flat.npy")
    assert flat.shape == (3, 4, 1)
    np.testing.assert_array_equal(flat[:, :, 0], arr[:, :, 0])
    np.savez(tmp_path / "z.npz", other=arr)
    with pytest.raises(InputError, match=r"z\.npz: no array under the key 'features'.*'other'"):
        load_map(tmp_path / "z.npz")


@pytest.mark.parametrize("mode, bands", [("L", 1), ("RGB", 3), ("RGBA", 4)])
def test_png_reader_scales_bands_to_unit_interval(tmp_path, mode, bands):
    from PIL import Image

    pixels = np.random.default_rng(3).integers(0, 256, size=(5, 7, bands), dtype=np.uint8)
    pixels[0, 0] = 255
    pixels[0, 1] = 0
    Image.fromarray(pixels[:, :, 0] if bands == 1 else pixels, mode=mode).save(tmp_path / "m.png")
    got = load_map(tmp_path / "m.png")
    assert got.shape == (5, 7, bands) and got.dtype == np.float32
    np.testing.assert_allclose(got, pixels / 255.0, rtol=0, atol=1e-7)


def test_png_maps_in_a_dataset(tmp_path):
    from PIL import Image

    (tmp_path / "maps").mkdir()
    Image.fromarray(np.full((4, 4, 3), 51, np.uint8), mode="RGB").save(tmp_path / "maps" / "img.png")
    (tmp_path / "paths.csv").write_text("path,map,row,col\nq,img,3,3\nq,img,2,2\n")
    ds = load_dataset(tmp_path)
    np.testing.assert_allclose(ds.maps["img"], 0.2, atol=1e-7)
    assert ds.paths[0].cells.tolist() == [[3, 3], [2, 2]]


def test_load_map_refuses_unknown_suffix(tmp_path):
    (tmp_path / "m.bmp").write_bytes(b"")
    with pytest.raises(InputError, match=r"m\.bmp: maps must be one of"):
        load_map(tmp_path / "m.bmp")


# ------------------------------------------------------------------------------------------- features


@pytest.mark.parametrize(
    "values, message",
    [
        (np.array([["a", "b"], ["c", "d"]]), r"map 'm': features must be numbers"),
        (np.ones((2, 2), complex), r"map 'm': features are complex"),
        (np.ones(4), r"map 'm': features must be \[H, W\] or \[H, W, C\]"),
    ],
)
def test_features_must_be_real_numbers(values, message):
    with pytest.raises(InputError, match=message):
        dataset_from_arrays({"m": values}, [("m", [(0, 0), (0, 1)])])


def test_non_finite_feature_is_named_by_map_row_col_channel(tmp_path):
    arr = _features(4, 5, 3)
    arr[2, 3, 1] = np.nan
    _make_dir(tmp_path, {"ok.npy": _features(4, 5, 3), "bad.npy": arr}, _rows("p", "ok", [(0, 0), (0, 1)]))
    with pytest.raises(InputError, match=r"bad\.npy: feature at row 2, col 3, channel 1 is nan"):
        load_dataset(tmp_path)
    arr[2, 3, 1] = 0
    arr[0, 1, 2] = np.inf
    with pytest.raises(InputError, match=r"map 'x': feature at row 0, col 1, channel 2 is inf"):
        dataset_from_arrays({"x": arr}, [("x", [(0, 0), (0, 1)])])


def test_maps_with_different_channel_counts_are_named(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3, 2), "b.npy": _features(3, 3, 3)}, _rows("p", "a", [(0, 0), (0, 1)]))
    with pytest.raises(InputError, match=r"b\.npy: map 'b' has 3 channels but map 'a' \(a\.npy\) has 2"):
        load_dataset(tmp_path)
    with pytest.raises(InputError, match=r"map 'b' has 3 channels but map 'a' has 2"):
        dataset_from_arrays({"a": _features(3, 3, 2), "b": _features(3, 3, 3)}, [])


# ------------------------------------------------------------------------------------ directory errors


def test_missing_maps_dir_and_paths_csv(tmp_path):
    with pytest.raises(InputError, match=r"no such data directory"):
        load_dataset(tmp_path / "nope")
    (tmp_path / "paths.csv").write_text("path,map,row,col\n")
    with pytest.raises(InputError, match=r"maps: missing"):
        load_dataset(tmp_path)
    (tmp_path / "paths.csv").unlink()
    (tmp_path / "maps").mkdir()
    with pytest.raises(InputError, match=r"paths\.csv: missing"):
        load_dataset(tmp_path)
    (tmp_path / "paths.csv").write_text("path,map,row,col\n")
    with pytest.raises(InputError, match=r"maps: no map files"):
        load_dataset(tmp_path)


def test_wrong_header(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3)}, _rows("p", "a", [(0, 0), (0, 1)]), header="id,map,r,c")
    with pytest.raises(InputError, match=r"paths\.csv line 1: header is 'id,map,r,c'; it must be path,map,row,col"):
        load_dataset(tmp_path)


def test_non_integer_row_or_col_names_line(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3)}, ["p,a,0,0", "p,a,0,1", "p,a,1.5,1"])
    with pytest.raises(InputError, match=r"paths\.csv line 4: row and col must be integers, got '1\.5' and '1'"):
        load_dataset(tmp_path)


def test_wrong_number_of_values_names_line(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3)}, ["p,a,0,0", "p,a,0"])
    with pytest.raises(InputError, match=r"paths\.csv line 3: expected 4 values"):
        load_dataset(tmp_path)


def test_unknown_map_lists_known_ones(tmp_path):
    _make_dir(tmp_path, {"alpha.npy": _features(3, 3), "beta.npy": _features(3, 3)},
              _rows("p", "alpha", [(0, 0), (0, 1)]) + _rows("q", "gamma", [(0, 0), (0, 1)]))
    with pytest.raises(InputError, match=r"paths\.csv line 4: map 'gamma' is not in .*known maps: 'alpha', 'beta'"):
        load_dataset(tmp_path)


def test_map_name_with_extension_gets_a_hint(tmp_path):
    _make_dir(tmp_path, {"alpha.npy": _features(3, 3)}, _rows("p", "alpha.npy", [(0, 0), (0, 1)]))
    with pytest.raises(InputError, match=r"line 2: map 'alpha\.npy' .*without its extension \('alpha'\)"):
        load_dataset(tmp_path)


def test_cell_off_the_map_says_its_size(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(4, 5)}, _rows("p", "a", [(0, 3), (0, 4), (0, 5)]))
    with pytest.raises(InputError, match=r"paths\.csv line 4 \(path 'p'\): cell \(row 0, col 5\) is off map 'a', which is 4\u00d75"):
        load_dataset(tmp_path)
    with pytest.raises(InputError, match=r"path 'p' cell 0: cell \(row -1, col 0\) is off map 'a', which is 4\u00d75"):
        dataset_from_arrays({"a": _features(4, 5)}, {"p": ("a", [(-1, 0), (0, 0)])})


def test_one_cell_path(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3)}, _rows("p", "a", [(0, 0), (0, 1)]) + _rows("solo", "a", [(1, 1)]))
    with pytest.raises(InputError, match=r"paths\.csv line 4 \(path 'solo'\): path 'solo' has only one cell"):
        load_dataset(tmp_path)
    with pytest.raises(InputError, match=r"path 'solo' cell 0: path 'solo' has only one cell"):
        dataset_from_arrays({"a": _features(3, 3)}, {"solo": ("a", [(1, 1)])})


def test_interleaved_paths_are_refused(tmp_path):
    rows = ["p,a,0,0", "p,a,0,1", "q,a,2,2", "q,a,2,1", "p,a,0,2"]
    _make_dir(tmp_path, {"a.npy": _features(3, 3)}, rows)
    with pytest.raises(InputError, match=r"paths\.csv line 6: path 'p' continues here, but its lines stopped at line 3"):
        load_dataset(tmp_path)


def test_path_changing_map_is_refused(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3), "b.npy": _features(3, 3)}, ["p,a,0,0", "p,b,0,1"])
    with pytest.raises(InputError, match=r"paths\.csv line 3: path 'p' is on map 'a' \(from line 2\)"):
        load_dataset(tmp_path)


def test_duplicate_map_names_with_two_extensions(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3), "a.npz": _features(3, 3)}, _rows("p", "a", [(0, 0), (0, 1)]))
    with pytest.raises(InputError, match=r"a\.npy and .*a\.npz: two map files are named 'a'"):
        load_dataset(tmp_path)


def test_channels_txt(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3, 2)}, _rows("p", "a", [(0, 0), (0, 1)]), channels=["slope", "water"])
    assert load_dataset(tmp_path).channels == ("slope", "water")
    (tmp_path / "channels.txt").write_text("slope\nwater\nroad\n")
    with pytest.raises(InputError, match=r"channels\.txt: 3 channel names for maps with 2 channels"):
        load_dataset(tmp_path)
    (tmp_path / "channels.txt").write_text("slope\nslope\n")
    with pytest.raises(InputError, match=r"channels\.txt line 2: channel name 'slope' appears twice"):
        load_dataset(tmp_path)
    with pytest.raises(InputError, match=r"1 channel name given for maps with 2 channels"):
        dataset_from_arrays({"a": _features(3, 3, 2)}, [], channels=["one"])


# --------------------------------------------------------------------------------- neighbours, repairs


def test_gap_is_an_error_naming_path_step_and_cells(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(6, 6)}, _rows("p", "a", [(0, 0), (0, 1), (0, 4)]))
    with pytest.raises(
        InputError,
        match=r"paths\.csv lines 3-4: path 'p' step 2 goes from cell \(0, 1\) to \(0, 4\), which are not neighbours "
        r"under 8-connectivity.*--fill-gaps",
    ):
        load_dataset(tmp_path)
    # A diagonal step is a gap under 4-connectivity only.
    with pytest.raises(InputError, match=r"path 'd' step 1 \(cells 0 and 1\) goes from cell \(0, 0\) to \(1, 1\).*4-conn"):
        dataset_from_arrays({"a": _features(3, 3)}, {"d": ("a", [(0, 0), (1, 1)])}, connectivity=4)
    assert dataset_from_arrays({"a": _features(3, 3)}, {"d": ("a", [(0, 0), (1, 1)])}, connectivity=8).paths[0].num_moves == 1


@pytest.mark.parametrize("connectivity", [4, 8])
def test_fill_gaps_walks_neighbour_cells_along_the_line(connectivity):
    cells = [(0, 0), (3, 7), (3, 8), (9, 2), (9, 3), (0, 0)]
    h, w = 10, 10
    ds = dataset_from_arrays({"a": _features(h, w)}, {"p": ("a", cells)}, connectivity=connectivity, fill_gaps=True)
    got = [tuple(c) for c in ds.paths[0].cells.tolist()]
    assert got[0] == cells[0] and got[-1] == cells[-1]
    assert all(are_neighbours(a, b, connectivity) for a, b in zip(got[:-1], got[1:]))
    # The given cells stay, in order, as a subsequence of the filled path.
    it = iter(got)
    assert all(any(g == c for g in it) for c in cells)
    gaps = sum(not are_neighbours(a, b, connectivity) for a, b in zip(cells[:-1], cells[1:]))
    assert ds.repairs["gaps_filled"] == gaps and gaps >= 3
    assert ds.repairs["cells_added"] == len(got) - len(cells)
    assert ds.repairs["repeats_dropped"] == 0


@pytest.mark.parametrize("connectivity", [4, 8])
def test_fill_line_is_shortest_and_near_the_line(connectivity):
    for (a, b) in [((0, 0), (3, 7)), ((5, 5), (0, 0)), ((2, 9), (7, 1)), ((4, 4), (4, 0)), ((1, 3), (6, 3))]:
        walk = fill_line(a, b, connectivity)
        dr, dc = abs(b[0] - a[0]), abs(b[1] - a[1])
        assert tuple(walk[0]) == a and tuple(walk[-1]) == b
        assert len(walk) - 1 == (max(dr, dc) if connectivity == 8 else dr + dc)
        assert all(are_neighbours(tuple(p), tuple(q), connectivity) for p, q in zip(walk[:-1], walk[1:]))
        # Every cell lies within one cell of the straight line between a and b.
        d = np.array(b, float) - np.array(a, float)
        rel = walk - np.array(a)
        dist = np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]) / np.hypot(*d)
        assert dist.max() <= 1.0
        if connectivity == 8 and dr and dc:
            # Bresenham: along the longer axis, the other coordinate is the line's, rounded (within 1/2).
            major, minor = (0, 1) if dr >= dc else (1, 0)
            ideal = rel[:, major] * d[minor] / d[major]
            assert np.abs(rel[:, minor] - ideal).max() <= 0.5


def test_fill_gaps_from_csv_counts_repairs(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(6, 6)}, _rows("p", "a", [(0, 0), (0, 4), (4, 4)]) + _rows("q", "a", [(5, 5), (5, 4)]))
    ds = load_dataset(tmp_path, connectivity=4, fill_gaps=True)
    assert ds.paths[0].cells.tolist() == [[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [1, 4], [2, 4], [3, 4], [4, 4]]
    assert ds.repairs == {"gaps_filled": 2, "cells_added": 6, "repeats_dropped": 0}
    assert ds.paths[1].cells.tolist() == [[5, 5], [5, 4]] and ds.paths[1].line == 5


def test_repeats_are_errors_unless_dropped(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(4, 4)}, _rows("p", "a", [(0, 0), (0, 1), (0, 1), (0, 1), (1, 1)]))
    with pytest.raises(InputError, match=r"paths\.csv lines 3-4: path 'p' step 2 repeats cell \(0, 1\).*--drop-repeats"):
        load_dataset(tmp_path)
    ds = load_dataset(tmp_path, drop_repeats=True)
    assert ds.paths[0].cells.tolist() == [[0, 0], [0, 1], [1, 1]]
    assert ds.repairs == {"gaps_filled": 0, "cells_added": 0, "repeats_dropped": 2}


def test_path_of_one_cell_after_dropping_repeats():
    with pytest.raises(InputError, match=r"path 'p' has only one cell after dropping 2 repeated cells"):
        dataset_from_arrays({"a": _features(3, 3)}, {"p": ("a", [(1, 1), (1, 1), (1, 1)])}, drop_repeats=True)


def test_repeats_then_gaps_together():
    ds = dataset_from_arrays({"a": _features(5, 5)}, {"p": ("a", [(0, 0), (0, 0), (0, 3)])},
                             connectivity=8, fill_gaps=True, drop_repeats=True)
    assert ds.paths[0].cells.tolist() == [[0, 0], [0, 1], [0, 2], [0, 3]]
    assert ds.repairs == {"gaps_filled": 1, "cells_added": 2, "repeats_dropped": 1}


def test_dataset_constructor_checks_paths():
    maps = {"a": _features(3, 3)}
    with pytest.raises(InputError, match=r"path 'p' step 1 .* not neighbours"):
        Dataset(maps=maps, paths=(DemoPath("p", "a", np.array([[0, 0], [2, 2]])),))
    with pytest.raises(InputError, match=r"path 'p' is on map 'z'"):
        Dataset(maps=maps, paths=(DemoPath("p", "z", np.array([[0, 0], [1, 1]])),))
    with pytest.raises(InputError, match=r"two paths are named 'p'"):
        p = DemoPath("p", "a", np.array([[0, 0], [1, 1]]))
        Dataset(maps=maps, paths=(p, p))
    with pytest.raises(InputError, match=r"connectivity must be 4 or 8"):
        Dataset(maps=maps, connectivity=6)


# ------------------------------------------------------------------------------------- select, split


def _many_maps(n):
    maps = {f"m{i:02d}": _features(3 + i % 3, 4, seed=i) for i in range(n)}
    paths = {f"p{i}{j}": (f"m{i:02d}", [(0, j), (1, j)]) for i in range(n) for j in range(2)}
    return dataset_from_arrays(maps, paths)


def test_select_maps():
    ds = _many_maps(4)
    sub = ds.select_maps(["m02", "m00"])
    assert list(sub.maps) == ["m02", "m00"]
    assert {p.map for p in sub.paths} == {"m00", "m02"} and len(sub.paths) == 4
    assert sub.channels == ds.channels
    with pytest.raises(InputError, match=r"no map 'zz' .*maps: 'm00', 'm01'"):
        ds.select_maps(["zz"])


def test_split_holds_out_whole_maps_reproducibly():
    ds = _many_maps(10)
    train, val = ds.split(0.3, seed=5)
    assert len(val.maps) == 3 and len(train.maps) == 7
    assert set(train.maps).isdisjoint(val.maps) and set(train.maps) | set(val.maps) == set(ds.maps)
    assert all(p.map in train.maps for p in train.paths) and all(p.map in val.maps for p in val.paths)
    assert len(train.paths) + len(val.paths) == len(ds.paths)
    again_train, again_val = ds.split(0.3, seed=5)
    assert list(again_val.maps) == list(val.maps) and again_train == train
    others = {tuple(ds.split(0.3, seed=s)[1].maps) for s in range(8)}
    assert len(others) > 1  # the seed matters
    # At least one map each side, even for tiny fractions.
    for fraction in (0.01, 0.99):
        t, v = _many_maps(2).split(fraction, seed=0)
        assert len(t.maps) == 1 and len(v.maps) == 1
    t, v = ds.split(0.0)
    assert t == ds and len(v.maps) == 0 and v.paths == () and v.num_channels == ds.num_channels


def test_split_errors():
    with pytest.raises(InputError, match=r"needs at least 2 maps; this dataset has 1"):
        _many_maps(1).split(0.5)
    with pytest.raises(InputError, match=r"val_fraction must be in \[0, 1\)"):
        _many_maps(3).split(1.0)
    with pytest.raises(InputError, match=r"val_fraction must be in \[0, 1\)"):
        _many_maps(3).split(-0.1)


# -------------------------------------------------------------------------------------------- GeoTIFF


def test_geotiff_without_rasterio_says_how_to_install(tmp_path, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_rasterio(name, *args, **kwargs):
        if name == "rasterio" or name.startswith("rasterio."):
            raise ImportError("no rasterio")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rasterio)
    (tmp_path / "g.tif").write_bytes(b"II*\x00")
    with pytest.raises(InputError, match=re.escape("reading GeoTIFF maps needs rasterio: pip install 'deepirl[geo]'")):
        load_map(tmp_path / "g.tif")


class _NorthUp:
    """A stand-in for an affine transform: x = west + size * col, y = north - size * row (and its inverse)."""

    def __init__(self, west, north, size, inverse=False):
        self.west, self.north, self.size, self.inverse = west, north, size, inverse

    def __invert__(self):
        return _NorthUp(self.west, self.north, self.size, not self.inverse)

    def __mul__(self, point):
        a, b = point
        if self.inverse:
            return (a - self.west) / self.size, (self.north - b) / self.size
        return self.west + self.size * a, self.north - self.size * b


def test_xy_to_cell_floors_the_inverse_transform():
    t = _NorthUp(1000.0, 2000.0, 10.0)
    assert xy_to_cell(t, 1005.0, 1995.0) == (0, 0)
    assert xy_to_cell(t, 1019.9, 1980.1) == (1, 1)
    assert xy_to_cell(t, 1020.0, 1980.0) == (2, 2)  # on an edge: the cell to the right and below
    assert xy_to_cell(t, 995.0, 2005.0) == (-1, -1)


def test_xy_header_needs_geotiff_maps(tmp_path):
    _make_dir(tmp_path, {"a.npy": _features(3, 3)}, ["p,a,0.5,0.5", "p,a,1.5,0.5"], header="path,map,x,y")
    with pytest.raises(InputError, match=r"paths\.csv line 2: x, y coordinates need a GeoTIFF map, but map 'a' is a\.npy"):
        load_dataset(tmp_path)


def test_geotiff_bands_and_xy_paths(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    bands = np.random.default_rng(4).random((3, 6, 8)).astype(np.float32)  # [C, H, W]
    transform = from_origin(1000.0, 2000.0, 10.0, 10.0)  # west, north, cell width, cell height
    (tmp_path / "maps").mkdir()
    for name in ("geo.tif", "other.tiff"):
        with rasterio.open(
            tmp_path / "maps" / name, "w", driver="GTiff", height=6, width=8, count=3, dtype="float32",
            crs="EPSG:32633", transform=transform,
        ) as dst:
            dst.write(bands)
    got = load_map(tmp_path / "maps" / "geo.tif")
    np.testing.assert_array_equal(got, np.moveaxis(bands, 0, -1))
    assert xy_to_cell(map_transform(tmp_path / "maps" / "geo.tif"), 1015.0, 1995.0) == (0, 1)
    # Cell (row r, col c) covers x in [1000 + 10c, 1010 + 10c), y in (1990 - 10r, 2000 - 10r].
    (tmp_path / "paths.csv").write_text(
        "path,map,x,y\n"
        "p,geo,1005.0,1995.0\n"    # (0, 0)
        "p,geo,1019.9,1985.0\n"    # (1, 1)
        "p,geo,1025.0,1975.0\n"    # (2, 2)
        "q,other,1079.0,1941.0\n"  # (5, 7)
        "q,other,1071.0,1949.0\n"  # (5, 7) again: a repeat
    )
    with pytest.raises(InputError, match=r"lines 5-6: path 'q' step 1 repeats cell \(5, 7\)"):
        load_dataset(tmp_path)
    text = (tmp_path / "paths.csv").read_text().replace("q,other,1071.0,1949.0", "q,other,1065.0,1949.0")
    (tmp_path / "paths.csv").write_text(text)
    ds = load_dataset(tmp_path)
    assert ds.paths[0].cells.tolist() == [[0, 0], [1, 1], [2, 2]]
    assert ds.paths[1].cells.tolist() == [[5, 7], [5, 6]]
    (tmp_path / "paths.csv").write_text("path,map,x,y\np,geo,1005.0,1995.0\np,geo,1085.0,1995.0\n")
    with pytest.raises(InputError, match=r"paths\.csv line 3: point \(x 1085\.0, y 1995\.0\) falls in cell \(row 0, col 8\), off map 'geo', which is 6\u00d78"):
        load_dataset(tmp_path)
    # row,col paths work on GeoTIFF maps too.
    (tmp_path / "paths.csv").write_text("path,map,row,col\np,geo,0,0\np,geo,1,0\n")
    assert load_dataset(tmp_path).paths[0].cells.tolist() == [[0, 0], [1, 0]]


def test_geotiff_nodata_is_refused_as_non_finite(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    bands = np.ones((2, 4, 5), dtype=np.int16)
    bands[1, 2, 3] = -9999
    with rasterio.open(
        tmp_path / "n.tif", "w", driver="GTiff", height=4, width=5, count=2, dtype="int16",
        transform=from_origin(0.0, 4.0, 1.0, 1.0), nodata=-9999,
    ) as dst:
        dst.write(bands)
    with pytest.raises(InputError, match=r"n\.tif: feature at row 2, col 3, channel 1 is nan"):
        load_map(tmp_path / "n.tif")
