"""Tests of the Python module: renders equal `mipcast render --values` bit for bit, errors are the right
exceptions, threads, reference counts and memory, and real DICOM series (skipped when ../shared is absent).

ctest runs them with PYTHONPATH at the module and MIPCAST_EXE naming the CLI (tests/CMakeLists.txt)."""
import gc
import io
import json
import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

import mipcast

EXE = os.environ.get("MIPCAST_EXE", "")
DATASETS = os.environ.get("MIPCAST_DATASETS", os.path.join(os.path.dirname(__file__), "../../../shared/datasets"))
LIDC = os.path.join(DATASETS, "lidc-idri-0001-ct-contrast", "dicom")
VS_MR = os.path.join(DATASETS, "vs-seg-mr-t1", "dicom")
TOPCOW = os.path.join(DATASETS, "topcow-cow-crops")
RAW_TYPES = {"uint8": "u8", "int16": "i16le", "uint16": "u16le", "float32": "f32le"}
needs_cli = pytest.mark.skipif(not os.access(EXE, os.X_OK), reason="MIPCAST_EXE does not name the mipcast command")


def sample(dtype, shape=(23, 31, 37), seed=1):
    """A volume with structure (a bright tube, a gradient) and noise, over the dtype's range."""
    rng = np.random.default_rng(seed)
    k, j, i = np.indices(shape, dtype=np.float64)
    tube = np.exp(-((j - shape[1] * 0.4) ** 2 + (i - shape[2] * 0.6) ** 2) / 8.0)
    base = 0.3 * k / shape[0] + 0.6 * tube + 0.1 * rng.random(shape)
    if dtype == np.int16:
        return (base * 6000 - 3000).astype(np.int16)
    if dtype == np.uint16:
        return (base * 65535).astype(np.uint16)
    if dtype == np.uint8:
        return (base * 255).astype(np.uint8)
    return (base * 1000 - 100.5).astype(dtype)


def cli_args(view):
    """The CLI's options for the keyword arguments of Renderer.render."""
    args = []
    for key, value in view.items():
        if key == "size":
            args += ["--size", f"{value[0]}x{value[1]}"]
        elif key == "crop":
            args += ["--crop", ",".join(map(str, value))]
        else:
            args += ["--" + key.replace("_", "-"), value if isinstance(value, str) else repr(value)]
    return args


def cli_values(tmp_path, inputs, view):
    """`mipcast render --values` of `inputs` (the CLI's input arguments) for the view."""
    out = tmp_path / "out.npy"
    cmd = [EXE, "render", *inputs, *cli_args(view), "-o", str(tmp_path / "out.png"), "--values", str(out), "-q"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return np.load(out)


def raw_input(tmp_path, arr, spacing=(1.0, 1.0, 1.0)):
    """Writes `arr` to a raw file; returns the CLI's input arguments that read it."""
    raw = tmp_path / "volume.raw"
    arr.astype(arr.dtype.newbyteorder("<")).tofile(raw)
    nz, ny, nx = arr.shape
    return [str(raw), "--raw-dims", f"{nx},{ny},{nz}", "--raw-type", RAW_TYPES[arr.dtype.name], "--spacing",
            ",".join(map(repr, spacing))]


def cli_render(tmp_path, arr, spacing, view):
    return cli_values(tmp_path, raw_input(tmp_path, arr, spacing), view)


def random_view(rng, shape):
    view = {"azimuth": float(rng.uniform(0, 360)), "elevation": float(rng.choice([0.0, 90.0, -90.0, rng.uniform(-90, 90)]))}
    view["size"] = (int(rng.integers(8, 70)), int(rng.integers(8, 70)))
    view["zoom"] = "fit" if rng.random() < 0.3 else float(rng.uniform(0.6, 2.5))
    view["mode"] = str(rng.choice(["mip", "minip", "aip"]))
    if rng.random() < 0.4:
        view["slab"] = float(rng.uniform(2, 20))
        if rng.random() < 0.5:
            view["slab_offset"] = float(rng.uniform(-5, 5))
    if rng.random() < 0.4:
        crop = []
        for n in reversed(shape):  # x, y, z
            lo = int(rng.integers(0, n - 1))
            crop += [lo, int(rng.integers(lo, n))]
        view["crop"] = tuple(crop)
    if rng.random() < 0.15 and view["zoom"] != "fit":
        view["perspective"] = float(rng.uniform(10, 60))
    return view


@needs_cli
@pytest.mark.parametrize("dtype,non_negative", [(np.int16, False), (np.int16, True), (np.uint16, False),
                                                (np.uint8, False)])
def test_render_equals_cli_values(tmp_path, dtype, non_negative):
    # Signed arrays without a negative value are stored unsigned, as the CLI stores the same bytes read from a file,
    # so that they render the same bits.
    arr = sample(dtype)
    if non_negative:
        arr = (arr.astype(np.int32) - arr.min()).astype(dtype)
    spacing = (0.8, 0.9, 1.3)
    vol = mipcast.Volume(arr, spacing=spacing)
    assert vol.info()["zero_copy"] and vol.array is arr
    r = mipcast.Renderer(vol)
    assert r.info()["dtype"] == ("int16" if dtype == np.int16 and not non_negative else "uint16")
    rng = np.random.default_rng(13)
    for _ in range(12):
        view = random_view(rng, arr.shape)
        img = r.render(**view)
        expected = cli_render(tmp_path, arr, spacing, view)
        assert img.dtype == (np.int16 if dtype == np.int16 and not non_negative else np.uint16)
        assert img.dtype == expected.dtype and img.shape == expected.shape, view
        assert np.array_equal(img, expected), view


@needs_cli
def test_float_arrays_are_mapped_as_the_cli_maps_raw_floats(tmp_path):
    arr = sample(np.float32)
    vol = mipcast.Volume(arr, spacing=(1, 1, 1))
    info = vol.info()
    assert not info["exact"] and not info["zero_copy"] and vol.array is None
    assert info["intercept"] == pytest.approx(float(arr.min()))
    assert info["slope"] == pytest.approx((float(arr.max()) - float(arr.min())) / 65535)
    assert info["min"] == pytest.approx(float(arr.min())) and info["max"] == pytest.approx(float(arr.max()), rel=1e-6)
    view = {"azimuth": 30.0, "elevation": 20.0, "size": (40, 30), "zoom": 1.0}
    assert np.array_equal(mipcast.Renderer(vol).render(**view), cli_render(tmp_path, arr, (1.0, 1.0, 1.0), view))
    # Whole numbers that fit 16 bits stay exact.
    exact = mipcast.Volume(np.round(arr).astype(np.float64))
    assert exact.info()["exact"] and exact.info()["dtype"] == "int16"


def test_engine_levels_and_blocks_give_one_image():
    arr = sample(np.int16, (40, 33, 50))
    vol = mipcast.Volume(arr, spacing=(0.7, 0.7, 1.1))
    view = {"azimuth": 33.0, "elevation": 17.0, "size": (64, 48), "zoom": "fit", "slab": 9.0}
    ref = mipcast.Renderer(vol, level="simple").render(**view)
    for opts in ({"block": 8}, {"block": 16, "threads": 1}, {"level": "skipping"}, {}):
        assert np.array_equal(mipcast.Renderer(vol, **opts).render(**view), ref), opts


def test_layouts_are_copied_and_render_the_same():
    arr = sample(np.uint16, (20, 24, 30))
    ref = mipcast.Renderer(mipcast.Volume(arr)).render(azimuth=40, elevation=10, size=(32, 32))
    for other in (np.asfortranarray(arr), arr.astype(">u2"), np.ascontiguousarray(arr[::-1])[::-1]):
        vol = mipcast.Volume(other)
        assert not vol.info()["zero_copy"]
        assert np.array_equal(mipcast.Renderer(vol).render(azimuth=40, elevation=10, size=(32, 32)), ref)
    # Every other x: a strided view is copied; the copy holds the same voxels as a contiguous one.
    strided = sample(np.uint16, (20, 24, 60))[:, :, ::2]
    a = mipcast.Renderer(mipcast.Volume(strided)).render(azimuth=10, size=(32, 32))
    b = mipcast.Renderer(mipcast.Volume(np.ascontiguousarray(strided))).render(azimuth=10, size=(32, 32))
    assert np.array_equal(a, b)
    # Other integer dtypes are converted: int32 values that fit int16 render as the int16 array does.
    i16 = sample(np.int16, (20, 24, 30))
    view = {"azimuth": 15, "size": (30, 30)}
    assert np.array_equal(mipcast.Renderer(mipcast.Volume(i16.astype(np.int32))).render(**view),
                          mipcast.Renderer(mipcast.Volume(i16)).render(**view))


def test_value_map_of_a_16_bit_array():
    arr = sample(np.uint16, (10, 12, 14)) // 16  # a CT stored without its rescale: HU = value - 1024
    vol = mipcast.Volume(arr, slope=1.0, intercept=-1024.0)
    info = vol.info()
    assert info["zero_copy"] and info["intercept"] == -1024 and info["min"] == arr.min() - 1024.0
    r = mipcast.Renderer(vol)
    assert r.info()["intercept"] == -1024 and r.info()["max"] == arr.max() - 1024.0
    img = r.render(azimuth=30, size=(20, 20))
    assert np.array_equal(mipcast.window(img, 40, 400, volume=r), mipcast.window(img, 40 + 1024, 400))
    assert np.array_equal(mipcast.window(img, 40, 400, volume=vol), mipcast.window(img, 40 + 1024, 400))
    with pytest.raises(ValueError, match="slope"):
        mipcast.Volume(arr.astype(np.float32), slope=2.0)
    with pytest.raises(ValueError):
        mipcast.Volume(arr, slope=0.0)


def test_info_and_to_numpy():
    arr = sample(np.int16, (10, 12, 14))
    vol = mipcast.Volume(arr, spacing=(0.5, 0.6, 2.0))
    info = vol.info()
    assert info["dims"] == (14, 12, 10) and vol.shape == arr.shape and info["spacing"] == (0.5, 0.6, 2.0)
    assert info["dtype"] == "int16" and info["array_dtype"] == "int16" and info["format"] == "array"
    assert (info["min"], info["max"]) == (arr.min(), arr.max()) and info["exact"]
    assert np.array_equal(vol.to_numpy(), arr) and vol.to_numpy() is not arr
    u8 = mipcast.Volume(arr.astype(np.uint8))
    assert u8.info()["dtype"] == "uint16" and u8.to_numpy().dtype == np.uint16
    ph = mipcast.phantom((40, 40, 30), spacing=(1, 1, 2))
    assert ph.info()["format"] == "phantom" and ph.info()["dtype"] == "int16" and ph.dims == (40, 40, 30)
    loaded = mipcast.load("phantom:40x40x30", spacing=(1, 1, 2))
    assert np.array_equal(loaded.to_numpy(), ph.to_numpy())
    r = mipcast.Renderer(vol, block=8, threads=1)
    rinfo = r.info()
    assert rinfo["dims"] == (14, 12, 10) and rinfo["block"] == 8 and r.threads == 1
    assert rinfo["min"] == arr.min() and rinfo["max"] == arr.max()
    img, stats = r.render(size=(20, 20), return_stats=True)
    assert img.shape == (20, 20) and stats["samples"] > 0 and stats["seconds"] >= 0
    assert stats["blocks_cast"] + stats["blocks_skipped"] > 0
    # A forced path renders what auto renders where it serves the view, and the stats name it.
    forced = mipcast.Renderer(vol, block=8, threads=1, path="planar")
    assert forced.info()["path"] == "planar" and rinfo["path"] == "auto"
    fimg, fstats = forced.render(size=(20, 20), elevation=30, return_stats=True)
    assert fstats["path"] == "planar" and np.array_equal(fimg, r.render(size=(20, 20), elevation=30))
    with pytest.raises(ValueError, match="steep cannot serve this view"):
        mipcast.Renderer(vol, path="steep").render(size=(20, 20))
    out = np.zeros((20, 20), np.int16)
    assert r.render(size=(20, 20), out=out) is out and np.array_equal(out, img)
    with pytest.raises(TypeError, match="out"):
        r.render(size=(20, 20), out=np.zeros((20, 20), np.uint16))
    for bad in (np.zeros((20, 21), np.int16), np.zeros((40, 20), np.int16)[::2], np.zeros((20, 20), np.int16).T):
        with pytest.raises(ValueError, match="out"):
            r.render(size=(20, 20), out=bad)
    readonly = np.zeros((20, 20), np.int16)
    readonly.flags.writeable = False
    with pytest.raises(ValueError, match="out"):
        r.render(size=(20, 20), out=readonly)


def test_rotate_yields_the_cli_azimuths():
    vol = mipcast.Volume(sample(np.int16, (20, 24, 30)), spacing=(1, 1, 1.5))
    r = mipcast.Renderer(vol)
    frames = r.rotate(frames=7, elevation=25, size=(30, 20), mode="aip")
    assert len(frames) == 7
    images = list(frames)
    assert len(images) == 7
    for i, img in enumerate(images):
        assert np.array_equal(img, r.render(azimuth=360 * i / 7, elevation=25, size=(30, 20), mode="aip", zoom=1))
    img, stats = next(iter(r.rotate(frames=2, return_stats=True)))
    assert stats["samples"] > 0
    with pytest.raises(ValueError, match="frames"):
        r.rotate(frames=0)
    with pytest.raises(ValueError, match="mode"):
        r.rotate(frames=3, mode="max")


@needs_cli
def test_rotate_frames_and_window_match_the_cli_pngs(tmp_path):
    arr = sample(np.int16, (20, 24, 30))
    out = tmp_path / "frames"
    subprocess.run([EXE, "rotate", *raw_input(tmp_path, arr), "--frames", "5", "--elevation", "10", "--size", "36x28",
                    "--window", "200,3000", "-o", str(out) + "/", "-q"], check=True, capture_output=True)
    Image = pytest.importorskip("PIL.Image")
    r = mipcast.Renderer(mipcast.Volume(arr))
    for i, img in enumerate(r.rotate(frames=5, elevation=10, size=(36, 28))):
        gray = mipcast.window(img, 200, 3000)
        assert gray.dtype == np.uint8 and gray.shape == (28, 36)
        assert np.array_equal(np.asarray(Image.open(out / f"frame_{i:04d}.png")), gray)


@needs_cli
def test_default_window_and_png_match_the_cli(tmp_path):
    arr = sample(np.int16, (20, 24, 30))
    png = tmp_path / "cli.png"
    done = subprocess.run([EXE, "render", *raw_input(tmp_path, arr), "--azimuth", "20", "--size", "40x30", "--zoom",
                           "fit", "-o", str(png)], check=True, capture_output=True, text=True)
    r = mipcast.Renderer(mipcast.Volume(arr))
    img = r.render(azimuth=20, size=(40, 30), zoom="fit")
    center, width = mipcast.default_window(img, volume=r)
    assert f"default window {center:g},{width:g}" in done.stderr
    Image = pytest.importorskip("PIL.Image")
    gray = mipcast.window(img, center, width)
    assert np.array_equal(np.asarray(Image.open(png)), gray)
    data = mipcast.encode_png(gray)
    assert isinstance(data, bytes) and data[:8] == b"\x89PNG\r\n\x1a\n"
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(data))), gray)
    assert mipcast.window_preset("lung") == (-600.0, 1500.0)


def test_array_errors():
    good = np.zeros((4, 5, 6), np.uint16)
    with pytest.raises(ValueError, match="3-D"):
        mipcast.Volume(np.zeros((4, 5), np.uint16))
    with pytest.raises(ValueError, match="3-D"):
        mipcast.Volume(np.zeros((2, 4, 5, 6), np.uint16))
    for dtype in (bool, np.complex64, np.float16, object, "U3"):
        with pytest.raises(TypeError, match="dtype"):
            mipcast.Volume(np.zeros((4, 5, 6), dtype))
    for shape in ((1, 5, 6), (4, 1, 6), (4, 5, 1), (0, 5, 6)):
        with pytest.raises(ValueError):
            mipcast.Volume(np.zeros(shape, np.int16))
    with pytest.raises(TypeError):
        mipcast.Volume("not an array")
    with pytest.raises(ValueError, match="spacing"):
        mipcast.Volume(good, spacing=(1, 1))
    for spacing in ((0, 1, 1), (1, -2, 1), (float("nan"), 1, 1), (float("inf"), 1, 1)):
        with pytest.raises(ValueError, match="spacing"):
            mipcast.Volume(good, spacing=spacing)
    with pytest.raises(TypeError, match="spacing"):
        mipcast.Volume(good, spacing="1,1,1")
    with pytest.raises(TypeError, match="spacing"):
        mipcast.Volume(good, spacing=(1, "a", 1))


def test_parameter_errors():
    r = mipcast.Renderer(mipcast.Volume(sample(np.int16, (10, 12, 14))))
    bad = [
        {"mode": "max"},
        {"zoom": "big"},
        {"zoom": -1.0},
        {"zoom": 0.0},
        {"size": (0, 10)},
        {"size": 0},
        {"size": (10, -3)},
        {"size": (100000, 10)},
        {"size": (10, 10, 10)},
        {"size": (2**40, 10)},
        {"slab": -1.0},
        {"slab_offset": 3.0},
        {"slab": float("nan")},
        {"crop": (0, 20, 0, 5, 0, 5)},
        {"crop": (5, 2, 0, 5, 0, 5)},
        {"crop": (-1, 2, 0, 5, 0, 5)},
        {"crop": (0, 2, 0, 5)},
        {"perspective": 200.0},
        {"perspective": 30.0, "zoom": "fit"},
        {"distance": 100.0},
        {"pixel_size": -1.0},
        {"elevation": float("nan")},
        {"azimuth": float("inf")},
        {"threads": -1},
    ]
    for kwargs in bad:
        with pytest.raises(ValueError) as e:
            r.render(**kwargs)
        assert "\n" not in str(e.value) and str(e.value), kwargs
    for kwargs in ({"size": "12x12"}, {"size": (1.5, 2)}, {"crop": "0,1,0,1,0,1"}, {"azimuth": "10"}, {"nope": 1}):
        with pytest.raises(TypeError):
            r.render(**kwargs)
    vol = mipcast.Volume(sample(np.int16, (10, 12, 14)))
    for kwargs, word in (({"block": 2}, "block"), ({"block": 300}, "block"), ({"threads": -1}, "threads"),
                         ({"threads": 5000}, "threads"), ({"level": "fastest"}, "level"), ({"simd": "NOPE"}, "")):
        with pytest.raises(ValueError, match=word):
            mipcast.Renderer(vol, **kwargs)
    with pytest.raises(TypeError):
        mipcast.Renderer(np.zeros((4, 4, 4), np.int16))
    with pytest.raises(TypeError, match="simd"):
        mipcast.Renderer(vol, simd=3)
    with pytest.raises(ValueError, match="path"):
        mipcast.Renderer(vol, path="diagonal")
    with pytest.raises(MemoryError):
        mipcast.Renderer(vol, memory_limit=1000)
    img = r.render(size=(8, 8))
    with pytest.raises(TypeError):
        mipcast.window(img.astype(np.float32), 0, 100)
    with pytest.raises(ValueError):
        mipcast.window(img[None], 0, 100)
    with pytest.raises(ValueError, match="width"):
        mipcast.window(img, 0, 0)
    with pytest.raises(TypeError):
        mipcast.window(img, 0, 100, volume=42)
    with pytest.raises(ValueError, match="preset"):
        mipcast.window_preset("sepia")
    with pytest.raises(TypeError):
        mipcast.encode_png(img)
    with pytest.raises(ValueError):
        mipcast.encode_png(np.zeros((2, 3, 3), np.uint8))
    with pytest.raises(ValueError, match="level"):
        mipcast.encode_png(np.zeros((2, 3), np.uint8), level=12)


def test_library_rules_name_the_keywords():
    # The library checks every rule, companions included; the message names the keyword argument.
    r = mipcast.Renderer(mipcast.Volume(sample(np.int16, (10, 12, 14))))
    for kwargs, message in (({"slab_offset": 3.0}, "slab_offset: needs a slab"),
                            ({"distance": 50.0}, "distance: needs a perspective camera"),
                            ({"perspective": 30.0, "pixel_size": 1.0}, "pixel_size: not for a perspective camera"),
                            ({"perspective": 30.0, "zoom": "fit"}, "zoom: 'fit' is not for a perspective camera"),
                            ({"oversample": 2}, "oversample: needs trilinear sampling"),
                            ({"crop": (5, 2, 0, 5, 0, 5)}, "crop: X0 must not exceed X1"),
                            ({"crop": (0, 5, 0, 5, 0, 20)}, "crop: Z1 = 20 is outside the volume (indices 0..9)"),
                            ({"mode": "max"}, "mode: unknown mode 'max'")):
        with pytest.raises(ValueError) as e:
            r.render(**kwargs)
        assert str(e.value).startswith(message), (kwargs, str(e.value))
    vol = mipcast.Volume(sample(np.int16, (10, 12, 14)))
    for kwargs, message in (({"block": 300}, "block: block edge must be in 4..255"),
                            ({"level": "blocked", "threads": 5000}, "threads: must be in 0..1024"),
                            ({"level": "fastest"}, "level: unknown level 'fastest'"),
                            ({"simd": "NOPE"}, "simd: 'NOPE' is not available here")):
        with pytest.raises(ValueError) as e:
            mipcast.Renderer(vol, **kwargs)
        assert str(e.value).startswith(message), (kwargs, str(e.value))


def test_load_errors(tmp_path):
    with pytest.raises(OSError, match="no-such"):
        mipcast.load(tmp_path / "no-such-file.nii")
    raw = tmp_path / "v.raw"
    np.zeros(100, np.uint16).tofile(raw)
    with pytest.raises((OSError, ValueError), match="raw"):
        mipcast.load(raw)
    with pytest.raises(OSError, match="size"):
        mipcast.load(raw, raw_dims=(4, 4, 4), raw_type="u16le", spacing=(1, 1, 1))
    with pytest.raises(ValueError, match="raw_type: unknown type"):
        mipcast.load(raw, raw_dims=(5, 5, 4), raw_type="u17le", spacing=(1, 1, 1))
    with pytest.raises(TypeError, match="raw_type"):
        mipcast.load(raw, raw_dims=(5, 5, 4), raw_type=16, spacing=(1, 1, 1))
    with pytest.raises(ValueError, match="raw_dims"):
        mipcast.load(raw, raw_dims=(5, 5), raw_type="u16le", spacing=(1, 1, 1))
    bad = tmp_path / "bad.nii"
    bad.write_bytes(b"\0" * 400)
    with pytest.raises(OSError):
        mipcast.load(bad)
    vol = mipcast.load(raw, raw_dims=(5, 5, 4), raw_type="u16le", spacing=(1, 1, 1))
    assert vol.info()["format"] == "raw" and vol.dims == (5, 5, 4)
    with pytest.raises(MemoryError):
        mipcast.load("phantom:64", memory_limit=1000)


def test_threads_render_at_once_and_right():
    vol = mipcast.Volume(sample(np.int16, (40, 50, 60)), spacing=(0.8, 0.8, 1.0))
    r = mipcast.Renderer(vol, threads=1)
    views = [{"azimuth": 17.0 * i, "elevation": 9.0 * (i % 5), "size": (48, 40), "mode": ["mip", "minip", "aip"][i % 3]}
             for i in range(12)]
    expected = [r.render(**v) for v in views]
    errors = []

    def work(t):
        try:
            for rep in range(4):
                for i in range(t, len(views), 4):
                    if not np.array_equal(r.render(**views[i]), expected[i]):
                        errors.append((t, rep, i))
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    workers = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    assert errors == []


def test_render_releases_the_gil():
    vol = mipcast.Volume(sample(np.uint16, (120, 120, 120)))
    r = mipcast.Renderer(vol, threads=1, level="blocked")  # slow on purpose: one thread, no skipping, scalar
    started, done = threading.Event(), threading.Event()

    def work():
        started.set()
        r.render(azimuth=30, elevation=20, size=(300, 300))
        done.set()

    t = threading.Thread(target=work)
    t.start()
    started.wait()
    count = 0
    while not done.is_set():
        count += 1
    t.join()
    assert count > 1000  # with the GIL held for the render, this thread would not run until it ends


def rss_kb():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def test_no_reference_or_memory_leak():
    arr = sample(np.int16, (40, 50, 60))
    base = sys.getrefcount(arr)
    vol = mipcast.Volume(arr)
    assert sys.getrefcount(arr) == base + 1  # the volume keeps the array
    r = mipcast.Renderer(vol)
    img = r.render(azimuth=10, size=(64, 64))
    assert sys.getrefcount(img) == 2
    for i in range(20):
        r.render(azimuth=i, size=(64, 64), crop=(0, 30, 0, 40, 0, 30), return_stats=True)
    gc.collect()
    before = rss_kb()
    for i in range(200):
        r.render(azimuth=1.7 * i, elevation=i % 40, size=(64, 64), return_stats=i % 2 == 0)
        for frame in r.rotate(frames=2, size=(16, 16)):
            mipcast.window(frame, 0, 1000)
        with pytest.raises(ValueError):
            r.render(mode="bad")
    gc.collect()
    assert rss_kb() - before < 4096
    assert sys.getrefcount(arr) == base + 1
    del r, vol
    gc.collect()
    assert sys.getrefcount(arr) == base


ZERO_COPY = textwrap.dedent(
    """
    import json, resource, sys
    import numpy as np
    import mipcast
    peak = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    nz, ny, nx = 256, 384, 384
    a = np.zeros((nz, ny, nx), np.int16)
    a += np.arange(nx, dtype=np.int16)  # every page touched, no temporary
    a[::3] += 1000
    base = peak()
    v = mipcast.Volume(a, spacing=(0.7, 0.7, 1.0))
    r = mipcast.Renderer(v, threads=1)
    img = r.render(size=(64, 64))
    print(json.dumps({"array": a.nbytes, "base": base, "after": peak(), "zero_copy": v.info()["zero_copy"]}))
    """
)


def test_zero_copy_peak_memory():
    out = subprocess.run([sys.executable, "-c", ZERO_COPY], check=True, capture_output=True, text=True,
                         env=dict(os.environ))
    m = json.loads(out.stdout)
    assert m["zero_copy"]
    # 48^3-cell blocks of 49^3 voxels (one of overlap), edge blocks whole: 8 x 8 x 6 of them, 1.2 arrays.
    bricks = 8 * 8 * 6 * 49**3 * 2
    grown = m["after"] - m["base"]
    assert grown < bricks + 0.2 * m["array"], m  # a copy of the array would add 1.0


def dataset(path):
    if not os.path.isdir(path):
        pytest.skip(f"{path} is absent")
    return path


@needs_cli
def test_lidc_dicom_series_equals_cli(tmp_path):
    path = dataset(LIDC)
    vol = mipcast.load(path)
    info = vol.info()
    assert info["format"] == "DICOM" and info["dims"] == (512, 512, 133) and info["dtype"] == "int16"
    assert info["min"] <= -1024 and info["slice_count"] == 133
    r = mipcast.Renderer(vol)
    for view in ({"azimuth": 0.0, "elevation": 0.0, "size": (256, 200), "zoom": "fit", "slab": 15.0},
                 {"azimuth": 63.0, "elevation": -20.0, "size": (200, 200), "zoom": 1.2, "mode": "minip",
                  "slab": 20.0, "slab_offset": -30.0}):
        assert np.array_equal(r.render(**view), cli_values(tmp_path, [path], view)), view


@needs_cli
def test_mr_series_and_float_metaimage_equal_cli(tmp_path):
    view = {"azimuth": 80.0, "elevation": 30.0, "size": (120, 100), "zoom": "fit"}
    path = dataset(VS_MR)
    vol = mipcast.load(path)
    assert vol.info()["dtype"] == "uint16"
    assert np.array_equal(mipcast.Renderer(vol).render(**view), cli_values(tmp_path, [path], view))
    mha = [os.path.join(dataset(TOPCOW), f) for f in sorted(os.listdir(TOPCOW)) if f.endswith(".mha")]
    assert mha
    vol = mipcast.load(mha[0])
    assert vol.info()["format"] == "MetaImage"
    assert np.array_equal(mipcast.Renderer(vol).render(**view), cli_values(tmp_path, [mha[0]], view))


@needs_cli
def test_brick_files_and_trilinear_sampling_equal_the_cli(tmp_path):
    arr = sample(np.int16, (30, 28, 36))
    spacing = (0.9, 0.8, 1.2)
    r = mipcast.Renderer(mipcast.Volume(arr, spacing=spacing), block=12)
    path = str(tmp_path / "v.mipc")
    r.save_bricks(path, "from the Python tests")
    mapped = mipcast.Renderer.open_bricks(path)
    assert mapped.description == "from the Python tests" and mapped.info()["block"] == 12
    for view in ({"azimuth": 20.0, "elevation": 30.0, "size": (40, 36), "zoom": 1.0},
                 {"azimuth": 70.0, "elevation": -20.0, "size": (33, 41), "zoom": 1.5, "sampling": "trilinear", "oversample": 2,
                  "mode": "aip"}):
        img = mapped.render(**view)
        assert np.array_equal(img, r.render(**view)), view
        assert np.array_equal(img, cli_values(tmp_path, [path], view)), view
    with pytest.raises(ValueError, match="oversample"):
        r.render(sampling="cell", oversample=2)
    with pytest.raises(ValueError, match="sampling"):
        r.render(sampling="cubic")
    (tmp_path / "bad.mipc").write_bytes(b"MIPCBRK\n" + bytes(100))
    with pytest.raises(ValueError, match="bad.mipc"):
        mipcast.Renderer.open_bricks(str(tmp_path / "bad.mipc"))


def nifti_with_pixdim(path, pixdim):
    """A NIfTI-1 file of 8x6x5 int16 voxels (1..240) with the given pixdim[1..3]."""
    import struct
    h = bytearray(352)
    struct.pack_into("<i", h, 0, 348)
    struct.pack_into("<8h", h, 40, 3, 8, 6, 5, 1, 1, 1, 1)
    struct.pack_into("<hh", h, 70, 4, 16)
    struct.pack_into("<8f", h, 76, 1, *pixdim, 1, 1, 1, 1)
    struct.pack_into("<f", h, 108, 352)
    h[344:348] = b"n+1\0"
    path.write_bytes(bytes(h) + np.arange(1, 241, dtype="<i2").tobytes())
    return str(path)


@needs_cli
def test_load_refuses_a_spacing_that_is_no_spacing_as_the_cli_does(tmp_path):
    bad = nifti_with_pixdim(tmp_path / "zero.nii", (1, 0, 1))
    with pytest.raises(OSError) as e:
        mipcast.load(bad)
    assert f"{bad}: pixdim[2] is 0: not a voxel spacing; spacing=(SX, SY, SZ) overrides it" in str(e.value)
    cli = subprocess.run([EXE, "info", bad], capture_output=True, text=True)
    assert cli.returncode == 1 and "pixdim[2] is 0: not a voxel spacing; --spacing SX,SY,SZ overrides it" in cli.stderr
    vol = mipcast.load(bad, spacing=(1, 2, 3))
    assert vol.info()["spacing"] == (1.0, 2.0, 3.0)


@needs_cli
def test_render_and_rotate_default_to_the_commands_zoom(tmp_path):
    """render() fits the volume as `mipcast render` does; rotate() takes zoom 1 as `mipcast rotate` does."""
    arr = sample(np.int16, (20, 24, 30))
    vol = mipcast.Volume(arr, spacing=(1, 1, 1.5))
    r = mipcast.Renderer(vol)
    view = {"azimuth": 30.0, "elevation": 20.0, "size": (40, 30)}
    assert np.array_equal(r.render(**view), cli_render(tmp_path, arr, (1, 1, 1.5), view))
    assert np.array_equal(r.render(**view), r.render(**view, zoom="fit"))
    assert not np.array_equal(r.render(**view), r.render(**view, zoom=1))
    first = next(iter(r.rotate(frames=3, elevation=20, size=(40, 30))))
    assert np.array_equal(first, r.render(azimuth=0, elevation=20, size=(40, 30), zoom=1))


@needs_cli
def test_open_takes_an_input_as_the_cli_does(tmp_path):
    # A raw file (bricked from its mapping), a phantom (in layers), a brick file (mapped) and a volume over the memory
    # limit (out of core) render what the command renders from the same input.
    arr = sample(np.int16)
    args = raw_input(tmp_path, arr, (0.8, 0.9, 1.3))
    view = {"azimuth": 30.0, "elevation": 20.0, "size": (40, 36)}
    r = mipcast.open(args[0], raw_dims=(37, 31, 23), raw_type="i16le", spacing=(0.8, 0.9, 1.3), path="planar")
    assert r.info()["path"] == "planar"
    assert np.array_equal(r.render(**view), cli_values(tmp_path, args, view))
    ph = mipcast.open("phantom:64x60x50")
    assert np.array_equal(ph.render(**view), cli_values(tmp_path, ["phantom:64x60x50"], view))
    bricks = tmp_path / "ph.mipc"
    ph.save_bricks(str(bricks))
    assert np.array_equal(mipcast.open(str(bricks)).render(**view), ph.render(**view))
    big = mipcast.open("phantom:256", memory_limit=16 << 20)
    assert np.array_equal(big.render(**view), cli_values(tmp_path, ["phantom:256"], view))
    with pytest.raises(OSError, match="nope.nii"):
        mipcast.open(str(tmp_path / "nope.nii"))
    with pytest.raises(MemoryError):
        mipcast.open("phantom:256", memory_limit=4 << 20)


@needs_cli
def test_depth_equals_cli_depth(tmp_path):
    """depth() gives the float32 (height, width) depth of `mipcast render --depth`, bit for bit; AIP has none."""
    vol = mipcast.phantom((48, 40, 36), (0.9, 0.8, 1.1))
    r = mipcast.Renderer(vol)
    for mode in ["mip", "minip"]:
        d = r.depth(30, 20, size=(40, 30), mode=mode)
        assert d.shape == (30, 40) and d.dtype == np.float32
        assert np.isfinite(d).any()
        out = tmp_path / "d.npy"
        subprocess.run([EXE, "render", "phantom:48x40x36", "--spacing", "0.9,0.8,1.1", "--azimuth", "30",
                        "--elevation", "20", "--size", "40x30", "--mode", mode, "-o", str(tmp_path / "d.png"),
                        "--depth", str(out)], check=True, capture_output=True, text=True)
        assert np.array_equal(np.load(out), d, equal_nan=True)
    with pytest.raises(ValueError, match="^mode: depth: aip has no sample of its own"):
        r.depth(mode="aip")


def test_vrt_render_equals_cli_values(tmp_path):
    """mode='vrt' gives the float32 RGBA values of `mipcast render --mode vrt --values`, bit for bit."""
    vol = mipcast.phantom((48, 40, 36), (0.9, 0.8, 1.1))
    r = mipcast.Renderer(vol)
    for tf, shading, shift in [("ct-angio", True, 0.0), ("ct-bone", False, -150.0)]:
        img = r.render(30, 20, size=(40, 30), mode="vrt", tf=tf, tf_shift=shift, shading=shading)
        assert img.shape == (30, 40, 4) and img.dtype == np.float32
        assert img[..., 3].max() > 0.5  # something opaque is there
        out = tmp_path / "v.npy"
        subprocess.run([EXE, "render", "phantom:48x40x36", "--spacing", "0.9,0.8,1.1", "--azimuth", "30",
                        "--elevation", "20", "--size", "40x30", "--mode", "vrt", "--tf", tf, "--tf-shift", str(shift),
                        "--shading", "on" if shading else "off", "-o", str(tmp_path / "v.png"), "--values", str(out)],
                       check=True, capture_output=True, text=True)
        assert np.array_equal(np.load(out), img)
    with pytest.raises(ValueError, match="^tf: 'nope' is neither a preset"):
        r.render(mode="vrt", tf="nope")
    with pytest.raises(ValueError, match="^tf_scale: must be > 0"):
        r.render(mode="vrt", tf_scale=0)
    with pytest.raises(ValueError, match="are for modes 'vrt' and 'mida'"):
        r.render(mode="mip", tf="ct-bone")
    assert "ct-angio" in mipcast.tf_presets()
    f = tmp_path / "angio.json"
    f.write_text(mipcast.tf_json("ct-angio"))
    assert json.loads(f.read_text())["units"] == "HU"
    assert np.array_equal(r.render(30, 20, size=(40, 30), mode="vrt", tf=str(f)),
                          r.render(30, 20, size=(40, 30), mode="vrt", tf="ct-angio"))


def test_enhanced_modes_equal_cli_values_and_depth(tmp_path):
    """dmip, lmip and mida give the values (and dmip, lmip the depth) of `mipcast render --values/--depth`, bit for
    bit; their parameters are refused by name outside their modes."""
    vol = mipcast.phantom((48, 40, 36), (0.9, 0.8, 1.1))
    r = mipcast.Renderer(vol)
    mip = r.render(30, 20, size=(40, 30))
    cases = [("dmip", {"depth_cue": 0.7}, ["--depth-cue", "0.7"]),
             ("lmip", {"threshold": 120.0}, ["--threshold", "120"]),
             ("mida", {"tf": "ct-angio", "mida_gamma": -0.3}, ["--tf", "ct-angio", "--mida-gamma", "-0.3"])]
    for mode, kw, flags in cases:
        img = r.render(30, 20, size=(40, 30), mode=mode, **kw)
        values, depth = tmp_path / "v.npy", tmp_path / "d.npy"
        cmd = [EXE, "render", "phantom:48x40x36", "--spacing", "0.9,0.8,1.1", "--azimuth", "30", "--elevation", "20",
               "--size", "40x30", "--mode", mode, "-o", str(tmp_path / "v.png"), "--values", str(values)] + flags
        cmd += ["--depth", str(depth)]
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        d = r.depth(30, 20, size=(40, 30), mode=mode, **kw)
        assert np.array_equal(np.load(depth), d, equal_nan=True)
        assert np.isfinite(d).any()
        if mode == "mida":
            assert img.shape == (30, 40, 4) and img.dtype == np.float32
            assert np.array_equal(np.load(values), img)
            continue
        assert img.dtype == mip.dtype and img.shape == mip.shape
        assert (img <= mip).all() and (img != mip).any()  # weighted down, or a local maximum below the ray's
        assert np.array_equal(np.load(values).astype(np.float64), img.astype(np.float64))
    with pytest.raises(ValueError, match="threshold"):
        r.render(mode="dmip", threshold=3)
    with pytest.raises(ValueError, match="depth.cue"):
        r.render(mode="dmip", depth_cue=2)
    with pytest.raises(ValueError, match="tf"):
        r.render(mode="mida")
