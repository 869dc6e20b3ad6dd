#!/usr/bin/env bash
# Installs every build, test, fuzzing and benchmark dependency of mipcast from Debian packages.
#   scripts/install-deps.sh          build, tests, sanitizers, fuzzers
#   scripts/install-deps.sh --extras also the optional tools: VTK comparison (python3-vtk9, xvfb), plots (matplotlib), dcm2niix (the DICOM load comparison)
# Idempotent: does nothing when all packages are present.
set -euo pipefail
PKGS=(
  cmake g++ make clang-format
  libinsighttoolkit5-dev libgdcm-dev  # ITK IO: DICOM (GDCM), NIfTI, NRRD, MetaImage
  libgdcm-tools                       # GDCM's package config expects its tools (else ~120 lines of configure noise)
  libhwy-dev                          # Google Highway: SIMD with run-time dispatch
  libtbb-dev                          # oneTBB: threads
  libcli11-dev                        # CLI11: command line
  libpng-dev zlib1g-dev               # PNG output, gzip
  libxxhash-dev                       # XXH3 checksums of .mipc brick files
  pkgconf libavcodec-dev libavformat-dev libavutil-dev  # FFmpeg: MP4 (H.264) and WebM (VP9) movies
  libgif-dev libwebp-dev              # looping GIF (giflib) and animated WebP (WebPAnimEncoder) movies
  libcpp-httplib-dev libboost-dev libturbojpeg0-dev  # mipcast serve: HTTP and WebSocket servers, quick JPEG frames while moving
  libcairo2-dev fonts-dejavu-core     # mipcast compare: the report picture and its labels
  nlohmann-json3-dev                  # mipcast compare's JSON (and the tests read it)
  libopenmpi-dev openmpi-bin          # mipcast --mpi: Open MPI (docs/distributed.md)
  ffmpeg                              # ffprobe: the tests decode the movies
  libgtest-dev libgmock-dev libbenchmark-dev
  pybind11-dev python3-pybind11 python3-dev python3-numpy python3-pytest  # the Python module and its tests
  python3-pil                         # the Python tests read the command's PNGs
  clang libclang-rt-14-dev libfuzzer-14-dev  # libFuzzer targets with ASan/UBSan
  chromium fonts-liberation nodejs    # the viewer's browser test (tests/browser: headless Chromium, puppeteer-core)
)
if [ "${1:-}" = "--extras" ]; then
  PKGS+=(python3-vtk9 xvfb python3-matplotlib dcm2niix)
fi
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
# Debian's nodejs comes without npm (NodeSource's includes it); the browser test's `npm ci` needs it.
command -v npm >/dev/null || missing+=(npm)
if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#PKGS[@]} packages present"
  exit 0
fi
echo "install-deps: installing ${missing[*]}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
