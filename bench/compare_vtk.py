#!/usr/bin/python3
"""Times VTK's CPU ray caster and mipcast on the same volume, rotation and image size, in one run.

VTK: vtkFixedPointVolumeRayCastMapper, maximum-intensity blend, linear interpolation, sample distance = the
smallest voxel spacing, automatic sample-distance adjustment off, one ray per pixel. mipcast: `mipcast bench
--elevations E` with its default (parallel) engine (render time only). Both: a full turn about z at elevation E
(default 0), orthographic, the volume's diagonal filling the image. Prints per thread count the mean ms per frame
of each and the ratio.

With --blend composite --tf PRESET|FILE.json: VTK's composite blend with shading on (ambient, diffuse, specular and
power as mipcast's defaults, 0.1 / 0.9 / 0.2 / 10), its scalar opacity, colour and gradient opacity built from the
same transfer function, opacity unit distance = the smallest spacing (mipcast's reference step); mipcast:
`mipcast bench --modes vrt --tf ...` (docs/vrt.md).

Needs Debian's python3-vtk9 and xvfb (scripts/install-deps.sh --extras); outside CI. Run:
  xvfb-run -a /usr/bin/python3 bench/compare_vtk.py [--input phantom:512x512x376] [--size 512] [--frames 36]
                                                    [--elevation E] [--blend composite --tf ct-bone]
"""
import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time


def vtk_rotation(path, size, frames, threads, elevation, tf=None):
    import vtk

    vtk.vtkObject.GlobalWarningDisplayOff()
    vtk.vtkMultiThreader.SetGlobalMaximumNumberOfThreads(threads)
    # The NRRD mipcast exports, read as raw data after its header (VTK's own NRRD reader is too strict).
    with open(path, "rb") as f:
        data = f.read(4096)
    end = data.index(b"\n\n") + 2
    fields = dict(l.split(": ", 1) for l in data[:end].decode().splitlines()[1:] if ": " in l)
    sizes = [int(x) for x in fields["sizes"].split()]
    reader = vtk.vtkImageReader2()
    reader.SetFileName(path)
    reader.SetHeaderSize(end)
    reader.SetFileDimensionality(3)
    reader.SetDataExtent(0, sizes[0] - 1, 0, sizes[1] - 1, 0, sizes[2] - 1)
    reader.SetDataSpacing(*[float(x) for x in fields["spacings"].split()])
    if fields["type"] == "short":
        reader.SetDataScalarTypeToShort()
    else:
        reader.SetDataScalarTypeToUnsignedShort()
    reader.SetDataByteOrderToLittleEndian()
    reader.Update()
    img = reader.GetOutput()
    lo, hi = img.GetScalarRange()
    spacing = img.GetSpacing()
    dims = img.GetDimensions()

    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputConnection(reader.GetOutputPort())
    mapper.SetBlendModeToMaximumIntensity()
    mapper.SetSampleDistance(min(spacing))
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetImageSampleDistance(1.0)
    mapper.SetNumberOfThreads(threads)

    prop = vtk.vtkVolumeProperty()
    prop.SetInterpolationTypeToLinear()
    opacity = vtk.vtkPiecewiseFunction()
    gray = vtk.vtkColorTransferFunction()
    if tf is None:
        opacity.AddPoint(lo, 1.0)
        opacity.AddPoint(hi, 1.0)
        gray.AddRGBPoint(lo, 0, 0, 0)
        gray.AddRGBPoint(hi, 1, 1, 1)
    else:
        mapper.SetBlendModeToComposite()
        for v, a in tf["opacity"]:
            opacity.AddPoint(v, a)
        for v, r, g, b in tf["color"]:
            gray.AddRGBPoint(v, r, g, b)
        if tf.get("gradient_opacity"):
            grad = vtk.vtkPiecewiseFunction()
            for v, a in tf["gradient_opacity"]:
                grad.AddPoint(v, a)
            prop.SetGradientOpacity(grad)
        prop.ShadeOn()
        prop.SetAmbient(0.1)
        prop.SetDiffuse(0.9)
        prop.SetSpecular(0.2)
        prop.SetSpecularPower(10)
        prop.SetScalarOpacityUnitDistance(min(spacing))
    prop.SetScalarOpacity(opacity)
    prop.SetColor(gray)
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)

    ren = vtk.vtkRenderer()
    ren.AddVolume(volume)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.SetSize(size, size)
    win.AddRenderer(ren)

    c = [(dims[a] - 1) * spacing[a] / 2 for a in range(3)]
    diag = 2 * math.sqrt(sum(x * x for x in c))
    cam = ren.GetActiveCamera()
    cam.ParallelProjectionOn()
    cam.SetParallelScale(diag / 2)
    times = []
    e = math.radians(elevation)
    for i in range(frames + 1):
        t = math.radians(360.0 * i / frames)
        # mipcast's camera (docs/geometry.md): forward f and up u at azimuth t, elevation e.
        f = (-math.sin(t) * math.cos(e), math.cos(t) * math.cos(e), -math.sin(e))
        u = (-math.sin(t) * math.sin(e), math.cos(t) * math.sin(e), math.cos(e))
        cam.SetFocalPoint(*c)
        cam.SetPosition(*[c[a] - f[a] * 2 * diag for a in range(3)])
        cam.SetViewUp(*u)
        ren.ResetCameraClippingRange()
        t0 = time.perf_counter()
        win.Render()
        if i > 0:  # the first frame builds VTK's acceleration structures
            times.append(time.perf_counter() - t0)
    return times


def mipcast_rotation(exe, inp, size, frames, threads, elevation, sampling, tf_file=None):
    extra = [] if sampling == "cell" else ["--sampling", "trilinear", "--oversample", sampling.split(":")[1]]
    variant = ["--elevations", f"{elevation:g}"] if tf_file is None else [
        "--elevation", f"{elevation:g}", "--modes", "vrt", "--tf", tf_file]
    r = subprocess.run([exe, "bench", inp, "--frames", str(frames), "--size", f"{size}x{size}", "--threads",
                        str(threads), "-q"] + variant + extra, capture_output=True, text=True, check=True)
    # The row "elevation E (or vrt)  min median avg max ratio": the average.
    m = re.search(r"^(?:elevation \S+|vrt)\s+[0-9.]+\s+[0-9.]+\s+([0-9.]+)", r.stdout, re.M)
    return float(m.group(1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mipcast", default=os.path.join(os.path.dirname(__file__), "..", "build", "release", "mipcast"))
    ap.add_argument("--input", default="phantom:512x512x376")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--frames", type=int, default=36)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--elevation", type=float, default=0.0)
    ap.add_argument("--sampling", default="cell",
                    help="mipcast's sampling: cell (default) or trilinear:N (equidistant, N samples per smallest spacing)")
    ap.add_argument("--blend", default="max", choices=["max", "composite"])
    ap.add_argument("--tf", default="ct-bone", help="composite: a preset or a transfer function .json (docs/vrt.md)")
    a = ap.parse_args()
    if a.sampling != "cell" and not re.fullmatch(r"trilinear:[1-9][0-9]?", a.sampling):
        ap.error(f"--sampling: expected cell or trilinear:N, got '{a.sampling}'")
    with tempfile.TemporaryDirectory() as tmp:
        nrrd = os.path.join(tmp, "volume.nrrd")
        subprocess.run([a.mipcast, "export", a.input, "-o", nrrd], check=True, capture_output=True)
        tf, tf_file = None, None
        if a.blend == "composite":
            tf_file = a.tf
            if not a.tf.endswith(".json"):
                tf_file = os.path.join(tmp, a.tf + ".json")
                subprocess.run([a.mipcast, "tf", a.tf, "-o", tf_file], check=True, capture_output=True)
            with open(tf_file) as f:
                tf = __import__("json").load(f)
        print(f"VTK {__import__('vtk').vtkVersion.GetVTKVersion()} vs mipcast on {a.input} at {a.size}x{a.size}, "
              f"{a.frames} frames of a rotation about z at elevation {a.elevation:g}, mipcast sampling {a.sampling}, "
              f"blend {a.blend}" + (f" ({a.tf}, shading on)" if tf else ""))
        print("threads   VTK ms/frame (median, min-max)   mipcast ms/frame (avg)   mipcast faster by")
        for n in [int(x) for x in a.threads.split(",")]:
            v = vtk_rotation(nrrd, a.size, a.frames, n, a.elevation, tf)
            m = mipcast_rotation(a.mipcast, a.input, a.size, a.frames, n, a.elevation, a.sampling, tf_file)
            vmean = statistics.mean(v) * 1e3
            print(f"{n:7d}   {vmean:9.1f} ({statistics.median(v) * 1e3:.1f}, {min(v) * 1e3:.1f}-{max(v) * 1e3:.1f})"
                  f"   {m:22.2f}   {vmean / m:14.1f}x")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
