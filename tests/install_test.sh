#!/usr/bin/env bash
# Installs the build tree into a fresh prefix, then builds and runs the examples as a separate project
# against it with find_package(mipcast): the installed headers, libraries and package config are complete.
#   tests/install_test.sh BUILD_DIR SOURCE_DIR
set -euo pipefail
build=$1
src=$2
work=$(mktemp -d "${TMPDIR:-/tmp}/mipcast-install.XXXXXX")
trap 'rm -rf "$work"' EXIT
cmake --install "$build" --prefix "$work/prefix" >/dev/null
test -x "$work/prefix/bin/mipcast"
"$work/prefix/bin/mipcast" --version >/dev/null
# The modules (ITK readers, movies) load from the prefix, beside the installed libmipcast_io.
"$work/prefix/bin/mipcast" export phantom:24 -o "$work/v.nrrd" -q >/dev/null
LD_DEBUG=files "$work/prefix/bin/mipcast" rotate "$work/v.nrrd" --size 32x32 --frames 2 -o "$work/v.gif" -q \
  2>"$work/ld.txt" >/dev/null
for module in itk movie; do
  if ! grep -q "file=$work/prefix/[^ ]*/libmipcast_$module.so .*dynamically loaded" "$work/ld.txt"; then
    echo "install test: libmipcast_$module.so not loaded from the prefix" >&2
    exit 1
  fi
done
test "$(head -c 3 "$work/v.gif")" = "GIF"
cmake -S "$src/examples" -B "$work/consumer" -DCMAKE_PREFIX_PATH="$work/prefix" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$work/consumer" -j2 >/dev/null
# The consumer's binaries find the installed libraries through their RUNPATH, not the build tree.
if ldd "$work/consumer/example_rotation" | grep -q "$build"; then
  echo "install test: example_rotation links the build tree" >&2
  exit 1
fi
"$work/consumer/example_buffer_to_values" | tee "$work/out.txt"
grep -q "mip at the line: 300, beside it: -1000" "$work/out.txt"
"$work/consumer/example_concurrent" | grep -q "cancelled: render: cancelled"
"$work/consumer/example_file_to_png" phantom:48 "$work/mip.png" >/dev/null
test "$(head -c 4 "$work/mip.png" | tail -c 3)" = "PNG"
if "$work/consumer/example_file_to_png" "$work/missing.nii" "$work/x.png" 2>"$work/err.txt"; then exit 1; fi
grep -q "missing.nii: no such file" "$work/err.txt"
test ! -e "$work/x.png"
# The Python module, where built: it imports from the prefix and loads the installed libraries.
python=$(sed -n 's/^MIPCAST_PYTHON:INTERNAL=//p' "$build/CMakeCache.txt")
if ls "$build"/python/mipcast*.so >/dev/null 2>&1 && [ -n "$python" ]; then
  module=$(find "$work/prefix" -name 'mipcast*.so' -path '*-packages/*')
  test -n "$module"
  if ldd "$module" | grep -q "$build"; then
    echo "install test: the Python module links the build tree" >&2
    exit 1
  fi
  PYTHONPATH=$(dirname "$module") "$python" -c "import mipcast; mipcast.Renderer(mipcast.phantom((16, 16, 16))).render()"
fi
echo "install test: installed package builds and runs the examples"
