#!/usr/bin/env bash
# Feeds mipcast one bad input of each class and prints a Markdown table: the class, the exit status, the
# stderr line, and whether an output file was left. docs/robustness.md holds its output.
#   scripts/bad-inputs.sh [MIPCAST]
set -uo pipefail
exe=$(realpath "${1:-build/release/mipcast}")
root=$(cd "$(dirname "$0")/.." && pwd)
w=$(mktemp -d)
trap 'rm -rf "$w"' EXIT
cd "$w"
mkdir -p empty junk dicom out
echo hello >junk/a.txt
head -c 1000 /dev/zero >junk/b.bin
head -c 100 /dev/zero >short.raw
printf 'ObjectType = Image\nNDims = 3\nDimSize = 64 64 64\nElementType = MET_SHORT\nElementDataFile = LOCAL\n' >t.mha
head -c 1000 /dev/urandom >>t.mha
printf 'NRRD0004\ntype: short\ndimension: 3\nsizes: 100 100 100\nendian: little\nencoding: raw\n\n' >big.nrrd
head -c 5000 /dev/zero >>big.nrrd
"$exe" export phantom:40 -o ok.nrrd >/dev/null 2>&1
"$exe" export phantom:20x20x2 -o thin.nrrd >/dev/null 2>&1
"$exe" brick phantom:40 -o ok.mipc >/dev/null 2>&1
python3 -c "import sys; b = bytearray(open('ok.mipc', 'rb').read()); b[-9000] ^= 4; open('bad.mipc', 'wb').write(b)"
head -c 6000 ok.mipc >cut.mipc
gzip -c ok.nrrd | head -c 3000 >cut.nii.gz
printf 'ObjectType = Image\nNDims = 3\nDimSize = 4 4 4\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n' >nan.mha
python3 -c "import struct,sys; sys.stdout.buffer.write(struct.pack('<64f', *([float('nan')]*64)))" >>nan.mha
printf 'NRRD0004\ntype: short\ndimension: 2\nsizes: 30 30\nendian: little\nencoding: raw\n\n' >flat.nrrd
head -c 1800 /dev/zero >>flat.nrrd
# DICOM: a valid 3-slice series from the fuzz seeds with one element length made absurd, and a file
# that passes the length check but makes GDCM abort (kept from fuzzing).
seeds=$(mktemp -d)
"$root/build/release/fuzz/mipcast_fuzz_seeds" "$seeds" >/dev/null 2>&1
python3 - "$seeds/dicom_series/seed_0" dicom <<'PY'
import sys, os
parts = open(sys.argv[1], 'rb').read().split(b"\n--mipcast-part--\n")
for i, p in enumerate(parts):
    p = bytearray(p)
    if i == 0:
        pos = 132
        while p[pos] == 2 and p[pos + 1] == 0:
            vr = bytes(p[pos + 4:pos + 6])
            long_form = vr in (b"OB", b"UN", b"SQ", b"UT")
            n = int.from_bytes(p[pos + 8:pos + 12] if long_form else p[pos + 6:pos + 8], "little")
            pos += (12 if long_form else 8) + n
        p[pos + 4:pos + 8] = (0x7FFFFFF0).to_bytes(4, "little")
    open(os.path.join(sys.argv[2], f"s{i}.dcm"), "wb").write(p)
PY
# The same series with its transfer syntax UID changed to MPEG-2 (a video syntax mipcast does not read).
mkdir -p mpeg2
python3 - "$seeds/dicom_series/seed_0" mpeg2 <<'PY'
import sys, os
uid = b"1.2.840.10008.1.2.4.100\0"
for i, p in enumerate(open(sys.argv[1], 'rb').read().split(b"\n--mipcast-part--\n")):
    pos, meta = 132, b""
    while p[pos] == 2 and p[pos + 1] == 0:
        elem, vr = int.from_bytes(p[pos + 2:pos + 4], "little"), p[pos + 4:pos + 6]
        long_form = vr in (b"OB", b"OW", b"UN", b"SQ", b"UT")
        head = 12 if long_form else 8
        n = int.from_bytes(p[pos + 8:pos + 12] if long_form else p[pos + 6:pos + 8], "little")
        value = uid if elem == 0x10 else p[pos + head:pos + head + n]
        size = len(value).to_bytes(4 if long_form else 2, "little")
        if elem != 0:
            meta += p[pos:pos + 6] + (b"\0\0" + size if long_form else size) + value
        pos += head + n
    group = b"\x02\x00\x00\x00UL\x04\x00" + len(meta).to_bytes(4, "little")
    open(os.path.join(sys.argv[2], f"s{i}.dcm"), "wb").write(p[:132] + group + meta + p[pos:])
PY
abort_case=$(ls "$root"/fuzz/regressions/dicom_series/crash-* 2>/dev/null | head -1)
if [ -n "$abort_case" ]; then
  mkdir -p abort
  python3 - "$abort_case" abort <<'PY'
import sys, os
for i, p in enumerate(open(sys.argv[1], 'rb').read().split(b"\n--mipcast-part--\n")[:16]):
    open(os.path.join(sys.argv[2], f"s{i}.dcm"), "wb").write(p)
PY
fi
rm -rf "$seeds"
# Incomplete and malformed voxels and geometry of each format (issue classes: scaled gzip NIfTI cut short, compressed
# streams holding half or more than their voxels, spacing that is no spacing, degenerate directions).
/usr/bin/python3 - <<'PY'
import gzip, struct, zlib
vox = bytes(range(1, 201)) * 40  # 20x20x20 u8, no zero
def nii(pixdim=(1, 1, 1), slope=0.0, inter=0.0, data=vox):
    h = bytearray(352)
    struct.pack_into('<i', h, 0, 348)
    struct.pack_into('<8h', h, 40, 3, 20, 20, 20, 1, 1, 1, 1)
    struct.pack_into('<hh', h, 70, 2, 8)
    struct.pack_into('<8f', h, 76, 1, *pixdim, 1, 1, 1, 1)
    struct.pack_into('<fff', h, 108, 352, slope, inter)
    h[344:348] = b'n+1\0'
    return bytes(h) + data
def nrrd(enc, data, geometry='spacings: 1 1 1'):
    return f'NRRD0004\ntype: uchar\ndimension: 3\nsizes: 20 20 20\n{geometry}\nencoding: {enc}\n\n'.encode() + data
def mha(data, compressed, spacing='1 1 1'):
    return (f'ObjectType = Image\nNDims = 3\nCompressedData = {compressed}\nElementSpacing = {spacing}\n'
            'DimSize = 20 20 20\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n').encode() + data
g = gzip.compress(nii(slope=2, inter=-1024))
files = {
    'scaled-cut.nii.gz': g[:len(g) // 3],
    'gz-long.nrrd': nrrd('gzip', gzip.compress(vox + b'x' * 100)),
    'z-half.mha': mha(zlib.compress(vox[:len(vox) // 2]), True),
    'pixdim0.nii': nii(pixdim=(1, 0, 1)),
    'spacing0.mha': mha(vox, False, '0 1 1'),
    'spacing-nan.nrrd': nrrd('raw', vox, 'spacings: 1 1 nan'),
    'parallel.nrrd': nrrd('raw', vox, 'space: left-posterior-superior\nspace directions: (1,0,0) (0,1,0) (0,2,0)'),
}
for name, b in files.items():
    open(name, 'wb').write(b)
PY

row() {
  local what=$1
  shift
  rm -f out/o.png
  local err rc
  err=$("$exe" "$@" 2>&1 >/dev/null | grep -v '^loaded\|^bricked\|^rendered' | head -3 | tr '\n' ' ')
  rc=${PIPESTATUS[0]}
  "$exe" "$@" >/dev/null 2>&1
  rc=$?
  local left="no"
  [ -e out/o.png ] && left="yes"
  ls -a out | grep -q '\.tmp\.' && left="temp file"
  err=${err//$w\//}
  printf '| %s | %s | `%s` | %s |\n' "$what" "$rc" "${err% }" "$left"
}
echo "| input | exit | message | output left |"
echo "|---|---|---|---|"
row "missing file" render nope.nii -o out/o.png
row "empty directory" render empty -o out/o.png
row "directory without DICOM" render junk -o out/o.png
row "DICOM element length past the end of the file" render dicom -o out/o.png
row "DICOM in a transfer syntax mipcast does not read" render mpeg2 -o out/o.png
[ -d abort ] && row "DICOM file that makes GDCM abort (fuzz finding)" render abort -o out/o.png
row "raw file shorter than its dims" render short.raw --raw-dims 10,10,10 --raw-type u8 --spacing 1,1,1 -o out/o.png
row "MetaImage with truncated data" render t.mha -o out/o.png
row "NRRD header larger than its data" render big.nrrd -o out/o.png
row "gzip NIfTI cut short" render cut.nii.gz -o out/o.png
row "scaled (scl_slope 2) gzip NIfTI cut to a third" render scaled-cut.nii.gz -o out/o.png
row "gzip NRRD that inflates to more bytes than declared" render gz-long.nrrd -o out/o.png
row "zlib MetaImage whose complete stream holds half the voxels" render z-half.mha -o out/o.png
row "NIfTI pixdim 0 on one axis" render pixdim0.nii -o out/o.png
row "MetaImage ElementSpacing 0 1 1" render spacing0.mha -o out/o.png
row "NRRD spacings 1 1 nan" render spacing-nan.nrrd -o out/o.png
row "NRRD with two parallel space directions" render parallel.nrrd -o out/o.png
row "2-D image" render flat.nrrd -o out/o.png
row "axis with 2 voxels is fine; 1 is not" render phantom:20x20x1 -o out/o.png
row "dims whose byte count overflows" render short.raw --raw-dims 4000000000,4000000000,4000000000 --raw-type u16le --spacing 1,1,1 -o out/o.png
row "dims beyond the memory limit" render phantom:100000x100000x1000 -o out/o.png
row "volume over --memory-limit, one layer of blocks too (else it renders out of core)" render phantom:512 --memory-limit 20 -o out/o.png
row "brick file with one voxel changed" render bad.mipc -o out/o.png
row "brick file cut short" render cut.mipc -o out/o.png
row "brick: output not a .mipc" brick ok.nrrd -o out/o.png
row "all voxels NaN" render nan.mha -o out/o.png
row "unknown raw type" render short.raw --raw-dims 10,10,1 --raw-type u17 --spacing 1,1,1 -o out/o.png
row "raw without spacing" render short.raw --raw-dims 10,10,1 --raw-type u8 -o out/o.png
row "bad --size" render ok.nrrd --size 0x10 -o out/o.png
row "bad --zoom" render ok.nrrd --zoom -2 -o out/o.png
row "bad --window" render ok.nrrd --window 40 -o out/o.png
row "bad --block" render ok.nrrd --block 2 -o out/o.png
row "bad --threads" render ok.nrrd --threads 5000 -o out/o.png
row "bad --repeats (bench)" bench ok.nrrd --repeats 0
row "unknown --simd" render ok.nrrd --simd NEON -o out/o.png
row "unknown --engine" render ok.nrrd --engine fast -o out/o.png
row "missing output directory" render ok.nrrd -o nodir/o.png
row "--values with another extension" render ok.nrrd -o out/o.png --values out/v.txt
row "compare: bad --against" compare ok.nrrd --against cubic:4 -o out/o.png
row "compare: bad --truth-oversample" compare ok.nrrd --truth-oversample 100 -o out/o.png
row "compare: -o not a .png" compare ok.nrrd -o out/o.jpg
printf '{"opacity": [[0, 0], [-5, 1]], "color": [[0, 1, 1, 1]]}' > unsorted.json
printf '{"opacity": [[0, 0], [5' > cut.json
row "vrt: unknown transfer function" render ok.nrrd --mode vrt --tf bone -o out/o.png
row "vrt: transfer function file missing" render ok.nrrd --mode vrt --tf none.json -o out/o.png
row "vrt: transfer function cut short" render ok.nrrd --mode vrt --tf cut.json -o out/o.png
row "vrt: transfer function points not increasing" render ok.nrrd --mode vrt --tf unsorted.json -o out/o.png
row "vrt: --tf-scale that collapses the points" render ok.nrrd --mode vrt --tf-scale 1e-300 -o out/o.png
row "vrt: --window with --mode vrt" render ok.nrrd --mode vrt --window 0,100 -o out/o.png
row "unknown option" render ok.nrrd --colour red -o out/o.png
