"""World coordinates and grid cells of any map: maps/NAME.transform.json, --cell pooling, the t column, .jpg maps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deepirl.errors import InputError
from deepirl.navigation.datadir import load_dataset, write_dataset
from deepirl.navigation.maps import load_map, read_map_file
from deepirl.navigation.transforms import pool_pixels, read_transform, world_to_pixel


def _features(h, w, c=2, seed=0):
    return np.random.default_rng(seed).random((h, w, c)).astype(np.float32)


def _data(root, maps, header, rows, transforms=None):
    """A data directory: ``maps`` NAME.npy -> array, ``rows`` paths.csv lines, ``transforms`` NAME -> JSON object."""
    (root / "maps").mkdir(parents=True)
    for name, arr in maps.items():
        np.save(root / "maps" / f"{name}.npy", arr)
    for name, record in (transforms or {}).items():
        (root / "maps" / f"{name}.transform.json").write_text(json.dumps(record))
    (root / "paths.csv").write_text("\n".join([header, *rows]) + "\n")
    return root


def _cells(root, **kwargs):
    return [p.cells.tolist() for p in load_dataset(root, **kwargs).paths]


def _transform(tmp_path, record):
    path = tmp_path / "m.transform.json"
    path.write_text(record if isinstance(record, str) else json.dumps(record))
    return read_transform(path)


# ----------------------------------------------------------------------------------------- homographies


def test_world_to_pixel_homography_against_cells_by_hand(tmp_path):
    # col = 2x + 1, row = 2y + 3: a 2x scale plus an offset.
    rows = ["p,m,0.1,-1.2", "p,m,0.6,-1.2", "p,m,0.6,-0.7", "p,m,1.45,-0.2"]
    _data(tmp_path, {"m": _features(8, 8)}, "path,map,x,y", rows, {"m": {"world_to_pixel": [[2, 0, 1], [0, 2, 3], [0, 0, 1]]}})
    # (0.1, -1.2): col 1.2, row 0.6 -> (0, 1); (0.6, -1.2): col 2.2 -> (0, 2); (0.6, -0.7): row 1.6 -> (1, 2);
    # (1.45, -0.2): col 3.9, row 2.6 -> (2, 3).
    assert _cells(tmp_path) == [[[0, 1], [0, 2], [1, 2], [2, 3]]]


def test_homography_divides_by_w_and_its_inverse_gives_the_same_cells(tmp_path):
    matrix = np.array([[2.0, 0, 1], [0, 2, 3], [0, 0, 1]])
    by_w = _transform(tmp_path, {"world_to_pixel": (4 * matrix).tolist()})  # the same homography, w = 4
    assert world_to_pixel(by_w.world_to_pixel, 1.45, -0.2, "here", by_w.where) == (2, 3)
    inverse = _transform(tmp_path, {"pixel_to_world": np.linalg.inv(matrix).tolist()})
    assert inverse.key == "pixel_to_world"
    np.testing.assert_allclose(inverse.world_to_pixel, matrix, atol=1e-12)
    for x, y, cell in ((0.1, -1.2, (0, 1)), (0.6, -0.7, (1, 2)), (1.45, -0.2, (2, 3))):
        assert world_to_pixel(inverse.world_to_pixel, x, y, "here", inverse.where) == cell
    # A perspective homography: w = 1 + x, so (x, y) = (1, 2) gives (u, v, w) = (3, 5, 2): col 1.5, row 2.5.
    perspective = _transform(tmp_path, {"world_to_pixel": [[2, 0, 1], [0, 2, 1], [1, 0, 1]]})
    assert world_to_pixel(perspective.world_to_pixel, 1.0, 2.0, "here", perspective.where) == (2, 1)


def test_affine_shorthand_y_up_and_y_down(tmp_path):
    up = _transform(tmp_path, {"origin": [100.0, 50.0], "pixel_size": 0.5})
    # col = (x - 100) / 0.5, row = (50 - y) / 0.5
    assert world_to_pixel(up.world_to_pixel, 100.25, 49.75, "", "") == (0, 0)
    assert world_to_pixel(up.world_to_pixel, 100.75, 48.9, "", "") == (2, 1)
    assert world_to_pixel(up.world_to_pixel, 101.0, 50.0, "", "") == (0, 2)  # on the edges: right and below
    down = _transform(tmp_path, {"origin": [100.0, 50.0], "pixel_size": [0.5, 2.0], "y_axis": "down"})
    # col = (x - 100) / 0.5, row = (y - 50) / 2
    assert world_to_pixel(down.world_to_pixel, 100.75, 53.9, "", "") == (1, 1)
    assert world_to_pixel(down.world_to_pixel, 100.75, 49.0, "", "") == (-1, 1)


def test_affine_x_y_paths_on_a_png_map_with_a_cell_size(tmp_path):
    from PIL import Image

    (tmp_path / "maps").mkdir()
    Image.fromarray(np.zeros((6, 8, 3), np.uint8)).save(tmp_path / "maps" / "img.png")
    (tmp_path / "maps" / "img.transform.json").write_text(json.dumps({"origin": [0, 6], "pixel_size": 1, "cell": 2}))
    # pixel (row, col) = (floor(6 - y), floor(x)); cell = pixel // 2
    (tmp_path / "paths.csv").write_text("path,map,x,y\np,img,0.5,5.5\np,img,2.5,5.5\np,img,4.9,3.1\n")
    data = load_dataset(tmp_path)
    assert data.maps["img"].shape == (3, 4, 3)
    assert data.paths[0].cells.tolist() == [[0, 0], [0, 1], [1, 2]]


# ------------------------------------------------------------------------------------------------ pooling


def test_pooling_means_with_ragged_edge_cells():
    pixels = _features(5, 7, 3, seed=3)
    pooled = pool_pixels(pixels, 3)
    assert pooled.shape == (2, 3, 3) and pooled.dtype == np.float32 and not pooled.flags.writeable
    by_hand = np.empty((2, 3, 3))
    for r, rows in enumerate((slice(0, 3), slice(3, 5))):  # the last row of cells holds 2 pixel rows
        for c, cols in enumerate((slice(0, 3), slice(3, 6), slice(6, 7))):  # the last column 1 pixel column
            by_hand[r, c] = pixels[rows, cols].reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(pooled, by_hand, rtol=1e-6)
    np.testing.assert_allclose(pooled[1, 2], pixels[3:5, 6].mean(axis=0), rtol=1e-6)  # a 2x1 corner cell
    assert pool_pixels(pixels, 1) is pixels


def test_cell_pools_maps_and_row_col_pixels(tmp_path):
    pixels = _features(7, 9, seed=5)
    rows = ["p,m,0,0", "p,m,1,3", "p,m,5,4", "p,m,6,8"]
    _data(tmp_path, {"m": pixels}, "path,map,row,col", rows)
    data = load_dataset(tmp_path, cell=3)
    np.testing.assert_allclose(data.maps["m"], pool_pixels(pixels, 3))
    assert data.maps["m"].shape == (3, 3, 2)
    assert data.paths[0].cells.tolist() == [[0, 0], [0, 1], [1, 1], [2, 2]]  # pixel // 3
    with pytest.raises(InputError, match=r"lines 2-3: path 'p' step 1 goes from cell \(0, 0\) to \(1, 3\)"):
        load_dataset(tmp_path, cell=1)


def test_many_points_in_one_cell_are_repeats(tmp_path):
    rows = ["p,m,0,0", "p,m,0,1", "p,m,1,1", "p,m,2,2"]
    _data(tmp_path, {"m": _features(4, 4)}, "path,map,row,col", rows)
    with pytest.raises(InputError, match=r"lines 2-3: path 'p' step 1 repeats cell \(0, 0\).*--drop-repeats"):
        load_dataset(tmp_path, cell=2)
    data = load_dataset(tmp_path, cell=2, drop_repeats=True)
    assert data.paths[0].cells.tolist() == [[0, 0], [1, 1]] and data.repairs["repeats_dropped"] == 2


def test_load_map_reads_the_sibling_transforms_cell(tmp_path):
    pixels = _features(6, 5, seed=2)
    np.save(tmp_path / "x.npy", pixels)
    np.testing.assert_array_equal(load_map(tmp_path / "x.npy"), pixels)
    (tmp_path / "x.transform.json").write_text('{"cell": 2}')
    got = load_map(tmp_path / "x.npy")
    assert got.shape == (3, 3, 2)
    np.testing.assert_allclose(got, pool_pixels(pixels, 2))
    assert load_map(tmp_path / "x.npy", cell=2).shape == (3, 3, 2)
    with pytest.raises(InputError, match=r"x\.transform\.json: cell is 2 but --cell \(cell=\) is 3 for map x\.npy"):
        load_map(tmp_path / "x.npy", cell=3)
    info = read_map_file(tmp_path / "x.npy")
    assert (info.pixels, info.cell) == ((6, 5), 2)


def test_conflicting_cell_sizes_in_a_dataset_are_refused(tmp_path):
    _data(tmp_path, {"a": _features(8, 8), "b": _features(8, 8)}, "path,map,row,col", ["p,b,0,0", "p,b,4,4"],
          {"b": {"cell": 4}})
    with pytest.raises(InputError, match=r"b\.transform\.json: cell is 4 but --cell \(cell=\) is 2 for map b\.npy"):
        load_dataset(tmp_path, cell=2)
    assert load_dataset(tmp_path, cell=4).maps["a"].shape == (2, 2, 2)  # the same as b's: no conflict
    data = load_dataset(tmp_path)  # each map its own: a at 1, b at 4
    assert data.maps["a"].shape == (8, 8, 2) and data.maps["b"].shape == (2, 2, 2)
    assert data.paths[0].cells.tolist() == [[0, 0], [1, 1]]
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(InputError, match=r"--cell \(cell=\) must be an integer >= 1"):
            load_dataset(tmp_path, cell=bad)


# ----------------------------------------------------------------------------------------- the t column


def test_t_column_orders_interleaved_lines(tmp_path):
    rows = ["p,m,0,0,3", "q,m,5,5,1", "p,m,0,2,5", "q,m,4,4,2", "p,m,0,1,4", "p,m,1,0,1.5"]
    _data(tmp_path, {"m": _features(6, 6)}, "path,map,row,col,t", rows)
    data = load_dataset(tmp_path)
    assert [p.name for p in data.paths] == ["p", "q"]  # in the order paths first appear
    assert data.paths[0].cells.tolist() == [[1, 0], [0, 0], [0, 1], [0, 2]]  # t 1.5, 3, 4, 5
    assert data.paths[0].line == 7  # the line of its first point, t 1.5
    assert data.paths[1].cells.tolist() == [[5, 5], [4, 4]]
    # A gap names the lines of the two points, in path order.
    (tmp_path / "paths.csv").write_text("path,map,row,col,frame\np,m,0,0,10\np,m,3,3,20\np,m,0,1,11\n")
    with pytest.raises(InputError, match=r"lines 4-3: path 'p' step 2 goes from cell \(0, 1\) to \(3, 3\)"):
        load_dataset(tmp_path)
    assert _cells(tmp_path, fill_gaps=True) == [[[0, 0], [0, 1], [1, 2], [2, 2], [3, 3]]]


def test_same_t_twice_in_a_path_is_refused_naming_both_lines(tmp_path):
    rows = ["p,m,0.5,3.5,1", "q,m,3.5,0.5,2", "p,m,1.5,3.5,2", "q,m,2.5,0.5,2"]
    _data(tmp_path, {"m": _features(4, 4)}, "path,map,x,y,frame", rows, {"m": {"origin": [0, 4], "pixel_size": 1}})
    with pytest.raises(InputError, match=r"paths\.csv lines 3 and 5: path 'q' has two points at frame 2"):
        load_dataset(tmp_path)


def test_t_column_values_and_maps_are_checked(tmp_path):
    _data(tmp_path, {"m": _features(4, 4), "n": _features(4, 4)}, "path,map,row,col,t", ["p,m,0,0,1", "p,m,0,1,soon"])
    with pytest.raises(InputError, match=r"paths\.csv line 3: t must be a number, got 'soon'"):
        load_dataset(tmp_path)
    (tmp_path / "paths.csv").write_text("path,map,row,col,t\np,m,0,0,1\nq,m,1,1,1\np,n,0,1,2\n")
    with pytest.raises(InputError, match=r"line 4: path 'p' is on map 'm' \(from line 2\) but this line puts it on 'n'"):
        load_dataset(tmp_path)
    (tmp_path / "paths.csv").write_text("path,map,row,col,t\np,m,0,0,1\np,m,0,1\n")
    with pytest.raises(InputError, match=r"line 3: expected 5 values \(path,map,row,col,t\), got 4"):
        load_dataset(tmp_path)
    (tmp_path / "paths.csv").write_text("path,map,row,col,time\np,m,0,0,1\n")
    with pytest.raises(InputError, match=r"line 1: header is 'path,map,row,col,time'.*fifth column t or frame"):
        load_dataset(tmp_path)


def test_interleaving_without_t_is_still_refused_with_a_hint(tmp_path):
    _data(tmp_path, {"m": _features(4, 4)}, "path,map,row,col", ["p,m,0,0", "q,m,2,2", "p,m,0,1"])
    with pytest.raises(InputError, match=r"line 4: path 'p' continues here.*add a t or frame column"):
        load_dataset(tmp_path)


# ----------------------------------------------------------------------------------------- refusals


def test_points_outside_the_map_name_their_line_and_the_size(tmp_path):
    _data(tmp_path, {"m": _features(5, 6)}, "path,map,row,col", ["p,m,0,0", "p,m,4,6"])
    with pytest.raises(InputError, match=r"paths\.csv line 3: the point is in pixel \(row 4, col 6\), off map 'm', "
                                         r"whose file is 5\u00d76 pixels \(rows 0-4, cols 0-5; 3\u00d73 cells of 2\)"):
        load_dataset(tmp_path, cell=2)  # col 6 is off the file, though 6 // 2 = 3 is no cell either
    (tmp_path / "paths.csv").write_text("path,map,x,y\np,m,0.5,4.5\np,m,0.5,5.5\n")
    (tmp_path / "maps" / "m.transform.json").write_text('{"origin": [0, 5], "pixel_size": 1}')
    with pytest.raises(InputError, match=r"paths\.csv line 3: point \(x 0\.5, y 5\.5\) falls in cell \(row -1, col 0\), "
                                         r"off map 'm', which is 5\u00d76"):
        load_dataset(tmp_path)


def test_x_y_on_a_map_without_a_transform_is_refused(tmp_path):
    _data(tmp_path, {"plain": _features(3, 3)}, "path,map,x,y", ["p,plain,0.5,0.5", "p,plain,1.5,0.5"])
    with pytest.raises(InputError, match=r"line 2: x, y coordinates need a GeoTIFF map, but map 'plain' is plain\.npy "
                                         r"and has no transform file; add maps/plain\.transform\.json"):
        load_dataset(tmp_path)
    (tmp_path / "maps" / "plain.transform.json").write_text('{"cell": 1}')  # a cell size alone maps no world
    with pytest.raises(InputError, match=r"add maps/plain\.transform\.json"):
        load_dataset(tmp_path)


@pytest.mark.parametrize("record, message", [
    ({"world_to_pixel": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "scale": 2}, r"unknown key 'scale'"),
    ({"world_to_pixel": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "pixel_to_world": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]},
     r"world_to_pixel and pixel_to_world both map the world to pixels"),
    ({"world_to_pixel": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "origin": [0, 0], "pixel_size": 1},
     r"world_to_pixel and origin both map"),
    ({"world_to_pixel": [[1, 2, 3], [2, 4, 6], [0, 0, 1]]}, r": world_to_pixel is singular"),
    ({"pixel_to_world": [[1, 0], [0, 1]]}, r": pixel_to_world must be a 3x3 matrix"),
    ({"world_to_pixel": [[1, 0, 0], [0, "1", 0], [0, 0, 1]]}, r": world_to_pixel row 2 must be a finite number"),
    ({"origin": [0, 0]}, r": pixel_size is missing"),
    ({"origin": [0, 0], "pixel_size": 0}, r": pixel_size must be > 0"),
    ({"origin": [0, 0], "pixel_size": 1, "y_axis": "north"}, r": y_axis must be \"up\" or \"down\""),
    ({"cell": 2.5}, r": cell must be an integer >= 1"),
    ({"cell": 0}, r": cell must be an integer >= 1"),
    ({}, r"gives neither a world mapping"),
    ([1, 2], r"a transform file is one JSON object"),
    ('{"cell": 2, "cell": 3}', r"key 'cell' appears twice"),
    ("{cell: 2}", r"not a valid transform file"),
])
def test_bad_transform_files_are_refused_naming_the_file_and_key(tmp_path, record, message):
    with pytest.raises(InputError, match=r"m\.transform\.json.*" + message):
        _transform(tmp_path, record)


def test_w_not_positive_is_refused_naming_the_line_and_the_file(tmp_path):
    _data(tmp_path, {"m": _features(4, 4)}, "path,map,x,y", ["p,m,1,1", "p,m,-1,1"],
          {"m": {"world_to_pixel": [[1, 0, 0], [0, 1, 0], [1, 0, 0.5]]}})  # w = x + 0.5
    with pytest.raises(InputError, match=r"paths\.csv line 3: point \(x -1\.0, y 1\.0\) maps to w = -0\.5 under "
                                         r".*m\.transform\.json \(world_to_pixel\); a point needs w > 0"):
        load_dataset(tmp_path)


def test_transform_files_without_their_map_are_refused(tmp_path):
    _data(tmp_path, {"m": _features(3, 3)}, "path,map,row,col", ["p,m,0,0", "p,m,0,1"], {"m.npy": {"cell": 1}})
    with pytest.raises(InputError, match=r"m\.npy\.transform\.json: a transform file for map 'm\.npy'.*name it m\.transform\.json"):
        load_dataset(tmp_path)
    (tmp_path / "maps" / "m.npy.transform.json").rename(tmp_path / "maps" / "m.Transform.json")
    with pytest.raises(InputError, match=r"m\.Transform\.json: a transform file is named exactly NAME\.transform\.json"):
        load_dataset(tmp_path)


def test_geotiff_transform_file_may_give_only_a_cell(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    with rasterio.open(tmp_path / "g.tif", "w", driver="GTiff", height=4, width=6, count=1, dtype="float32",
                       transform=from_origin(1000.0, 2000.0, 10.0, 10.0)) as dst:
        dst.write(np.ones((1, 4, 6), np.float32))
    (tmp_path / "g.transform.json").write_text('{"origin": [0, 0], "pixel_size": 1}')
    with pytest.raises(InputError, match=r"g\.transform\.json: origin: map g\.tif is a GeoTIFF"):
        load_map(tmp_path / "g.tif")
    (tmp_path / "g.transform.json").write_text('{"cell": 2}')
    assert load_map(tmp_path / "g.tif").shape == (2, 3, 1)


# --------------------------------------------------------------------------------------------- images


def test_jpg_and_jpeg_maps_are_read_like_png(tmp_path):
    from PIL import Image

    (tmp_path / "maps").mkdir()
    grey = np.full((4, 6), 128, np.uint8)
    Image.fromarray(grey, mode="L").save(tmp_path / "maps" / "a.jpg")
    Image.fromarray(np.full((4, 6), 200, np.uint8), mode="L").save(tmp_path / "maps" / "b.JPEG")
    got = load_map(tmp_path / "maps" / "a.jpg")
    assert got.shape == (4, 6, 1) and got.dtype == np.float32
    np.testing.assert_allclose(got, 128 / 255, atol=2 / 255)  # JPEG is lossy, a flat image nearly exact
    (tmp_path / "paths.csv").write_text("path,map,row,col\np,a,0,0\np,b,0,1\n")
    with pytest.raises(InputError, match=r"path 'p' is on map 'a'"):
        load_dataset(tmp_path)
    (tmp_path / "paths.csv").write_text("path,map,row,col\np,a,0,0\np,a,0,1\nq,b,1,1\nq,b,2,2\n")
    assert set(load_dataset(tmp_path).maps) == {"a", "b"}
    Image.fromarray(grey, mode="L").save(tmp_path / "maps" / "a.png")
    with pytest.raises(InputError, match=r"a\.jpg and .*a\.png: two map files are named 'a'"):
        load_dataset(tmp_path)


# --------------------------------------------------------------------------------- write and read back


def test_write_dataset_round_trips_a_pooled_dataset(tmp_path):
    from PIL import Image

    src = tmp_path / "src"
    (src / "maps").mkdir(parents=True)
    Image.fromarray(np.random.default_rng(1).integers(0, 255, (9, 10, 3), dtype=np.uint8)).save(src / "maps" / "img.png")
    (src / "maps" / "img.transform.json").write_text('{"origin": [0, 0], "pixel_size": 0.5, "y_axis": "down", "cell": 3}')
    (src / "paths.csv").write_text("path,map,x,y,t\np,img,0.2,0.2,0\np,img,1.7,0.2,1\np,img,1.7,1.7,2\n")
    data = load_dataset(src)
    assert data.maps["img"].shape == (3, 4, 3) and data.paths[0].cells.tolist() == [[0, 0], [0, 1], [1, 1]]
    out = write_dataset(tmp_path / "out", data)
    assert sorted(p.name for p in (out / "maps").iterdir()) == ["img.npy"]
    assert load_dataset(out) == data
    # Writing over a directory with transform files removes them: they would re-pool the maps written.
    write_dataset(src, data, overwrite=True)
    assert sorted(p.name for p in (src / "maps").iterdir()) == ["img.npy"]
    assert load_dataset(src) == data


# ----------------------------------------------------------------------------------------- the commands


def test_predict_map_pools_as_the_sibling_transform_says(tmp_path, capsys):
    import jax
    from PIL import Image

    from deepirl.cli import main
    from deepirl.navigation.network import build_cost_network
    from deepirl.saved import save_model

    network = build_cost_network("linear", 3, mean=np.zeros(3), std=np.ones(3), key=jax.random.PRNGKey(0))
    save_model(network, tmp_path / "model", metadata={"kind": "navigation", "channels": ["r", "g", "b"], "navigation": {}})
    Image.fromarray(np.random.default_rng(2).integers(0, 255, (10, 7, 3), dtype=np.uint8)).save(tmp_path / "x.jpg")
    (tmp_path / "x.transform.json").write_text('{"cell": 4}')
    out = tmp_path / "reward.npy"
    assert main(["predict", "--model", str(tmp_path / "model"), "--map", str(tmp_path / "x.jpg"), "--out", str(out)]) == 0
    assert np.load(out).shape == (3, 2)
    expected = -np.asarray(network(load_map(tmp_path / "x.jpg")), np.float64)
    np.testing.assert_allclose(np.load(out), expected)
    assert main(["predict", "--model", str(tmp_path / "model"), "--map", str(tmp_path / "x.jpg"), "--out", str(out),
                 "--cell", "4"]) == 0
    capsys.readouterr()
    assert main(["predict", "--model", str(tmp_path / "model"), "--map", str(tmp_path / "x.jpg"), "--out", str(out),
                 "--cell", "2"]) == 1
    assert "x.transform.json: cell is 4 but --cell (cell=) is 2 for map x.jpg" in capsys.readouterr().err
    visits = tmp_path / "visits.npy"
    assert main(["forecast", "--model", str(tmp_path / "model"), "--map", str(tmp_path / "x.jpg"), "--start", "0", "0",
                 "--goal", "2", "1", "--out", str(tmp_path / "f.png"), "--npy", str(visits)]) == 0
    assert np.load(visits).shape == (3, 2)
    # evaluate --data --cell: the same pooling for a dataset, passed through.
    data = tmp_path / "data"
    (data / "maps").mkdir(parents=True)
    Image.fromarray(np.random.default_rng(3).integers(0, 255, (8, 8, 3), dtype=np.uint8)).save(data / "maps" / "y.png")
    (data / "paths.csv").write_text("path,map,row,col\np,y,1,2\np,y,7,7\n")
    assert main(["evaluate", "--model", str(tmp_path / "model"), "--data", str(data), "--cell", "4"]) == 0
    assert "1 map (2x2, 3 channels), 1 path, 1 move" in capsys.readouterr().out


def test_the_models_cell_size_pools_maps_without_a_transform(tmp_path):
    """A model trained with --cell K pools a map that has no transform file by K in predict and forecast."""
    import jax

    from deepirl.cli import main
    from deepirl.navigation.network import build_cost_network
    from deepirl.saved import save_model

    network = build_cost_network("linear", 2, mean=np.zeros(2), std=np.ones(2), key=jax.random.PRNGKey(0))
    save_model(network, tmp_path / "model", metadata={"kind": "navigation", "channels": ["a", "b"], "navigation": {},
                                                      "cell": 3})
    np.save(tmp_path / "m.npy", np.random.default_rng(4).random((9, 6, 2)).astype(np.float32))
    out = tmp_path / "reward.npy"
    assert main(["predict", "--model", str(tmp_path / "model"), "--map", str(tmp_path / "m.npy"), "--out", str(out)]) == 0
    assert np.load(out).shape == (3, 2)
    assert main(["predict", "--model", str(tmp_path / "model"), "--map", str(tmp_path / "m.npy"), "--out", str(out),
                 "--cell", "1"]) == 0
    assert np.load(out).shape == (9, 6)
    visits = tmp_path / "visits.npy"
    assert main(["forecast", "--model", str(tmp_path / "model"), "--map", str(tmp_path / "m.npy"), "--start", "0", "0",
                 "--goal", "2", "1", "--out", str(tmp_path / "f.png"), "--npy", str(visits)]) == 0
    assert np.load(visits).shape == (3, 2)
