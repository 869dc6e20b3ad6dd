#!/usr/bin/env bash
# Peak resident memory of an out-of-core render, per input format: a 2 GiB volume (phantom:1024x1024x1024, int16)
# written as raw, NIfTI (.nii, .nii.gz), NRRD (raw, gzip), MetaImage (raw, zlib) and a DICOM series, each rendered
# with --memory-limit LIMIT and in memory; prints a Markdown table (peak RSS from /usr/bin/time, file-backed pages
# included) and whether the two images' values are identical.
#   scripts/out-of-core-rss.sh [DIR] [LIMIT_MIB] [MIPCAST]   (MIPCAST_OOC_INPUTS="big.nii dicom": some of them)
set -euo pipefail
dir=${1:-build/ooc}
limit=${2:-1024}
exe=$(realpath "${3:-build/release/mipcast}")
n=${MIPCAST_OOC_EDGE:-1024}
mkdir -p "$dir"
cd "$dir"
[ -f big.nrrd ] || "$exe" export "phantom:${n}x${n}x${n}" -q -o big.nrrd
/usr/bin/python3 - "$n" <<'PY'
import os, struct, sys, zlib, shutil
n = int(sys.argv[1])
hdr = open('big.nrrd', 'rb').read(4096)
start = hdr.index(b'\n\n') + 2
def data(chunk=1 << 24):
    with open('big.nrrd', 'rb') as f:
        f.seek(start)
        while True:
            b = f.read(chunk)
            if not b: return
            yield b
def plain(path, head):
    if os.path.exists(path): return
    with open(path + '.tmp', 'wb') as o:
        o.write(head)
        for b in data(): o.write(b)
    os.rename(path + '.tmp', path)
def packed(path, head, wbits, head_in_stream=b''):
    if os.path.exists(path): return
    c = zlib.compressobj(1, zlib.DEFLATED, wbits)
    with open(path + '.tmp', 'wb') as o:
        o.write(head)
        o.write(c.compress(head_in_stream))
        for b in data(): o.write(c.compress(b))
        o.write(c.flush())
    os.rename(path + '.tmp', path)
nii = bytearray(352)
struct.pack_into('<i', nii, 0, 348)
struct.pack_into('<8h', nii, 40, 3, n, n, n, 1, 1, 1, 1)
struct.pack_into('<hh', nii, 70, 4, 16)
struct.pack_into('<8f', nii, 76, 1, 1, 1, 1, 1, 1, 1, 1)
struct.pack_into('<f', nii, 108, 352)
struct.pack_into('<h', nii, 252, 0)
nii[344:348] = b'n+1\0'
plain('big.raw', b'')
plain('big.nii', bytes(nii))
packed('big.nii.gz', b'', 31, bytes(nii))
nrrd = f'NRRD0004\ntype: short\ndimension: 3\nsizes: {n} {n} {n}\nspacings: 1 1 1\nendian: little\nencoding: gzip\n\n'
packed('bigz.nrrd', nrrd.encode(), 31)
mha = 'ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\nCompressedData = {}\n' \
      f'ElementSpacing = 1 1 1\nDimSize = {n} {n} {n}\nElementType = MET_SHORT\nElementDataFile = LOCAL\n'
plain('big.mha', mha.format('False').encode())
packed('bigz.mha', mha.format('True').encode(), 15)
# A DICOM series of n axial CT slices (implicit VR little endian, native pixels), one per file.
if not os.path.exists('dicom/done'):
    os.makedirs('dicom', exist_ok=True)
    def el(g, e, v):
        if isinstance(v, str): v = v.encode() + (b' ' if len(v) % 2 else b'')
        return struct.pack('<HHI', g, e, len(v)) + v
    def us(v): return struct.pack('<H', v)
    meta = el(2, 1, b'\0\1') + el(2, 2, '1.2.840.10008.5.1.4.1.1.2') + el(2, 3, '1.2.3.4.1') + \
        el(2, 0x10, '1.2.840.10008.1.2') + el(2, 0x12, '1.2.3.4')
    # File meta information is explicit VR: written as such.
    def ex(g, e, vr, v):
        if isinstance(v, str): v = v.encode() + (b'\0' if len(v) % 2 else b'')
        if vr in (b'OB', b'OW', b'UN', b'SQ'): return struct.pack('<HH', g, e) + vr + b'\0\0' + struct.pack('<I', len(v)) + v
        return struct.pack('<HH', g, e) + vr + struct.pack('<H', len(v)) + v
    with open('big.nrrd', 'rb') as f:
        f.seek(start)
        for z in range(n):
            sop = f'1.2.3.4.{z + 1}'
            m = ex(2, 1, b'OB', b'\0\1') + ex(2, 2, b'UI', '1.2.840.10008.5.1.4.1.1.2') + ex(2, 3, b'UI', sop) + \
                ex(2, 0x10, b'UI', '1.2.840.10008.1.2') + ex(2, 0x12, b'UI', '1.2.3.4')
            m = ex(2, 0, b'UL', struct.pack('<I', len(m))) + m
            ds = el(8, 0x16, '1.2.840.10008.5.1.4.1.1.2') + el(8, 0x18, sop) + el(8, 0x60, 'CT') + \
                el(0x20, 0xd, '1.2.3') + el(0x20, 0xe, '1.2.3.4') + el(0x20, 0x13, str(z + 1)) + \
                el(0x20, 0x32, f'0\\0\\{z}') + el(0x20, 0x37, '1\\0\\0\\0\\1\\0') + \
                el(0x28, 2, us(1)) + el(0x28, 4, 'MONOCHROME2') + el(0x28, 0x10, us(n)) + el(0x28, 0x11, us(n)) + \
                el(0x28, 0x30, '1\\1') + el(0x28, 0x100, us(16)) + el(0x28, 0x101, us(16)) + el(0x28, 0x102, us(15)) + \
                el(0x28, 0x103, us(1)) + el(0x7fe0, 0x10, f.read(2 * n * n))
            with open(f'dicom/s{z:05d}.dcm', 'wb') as o: o.write(b'\0' * 128 + b'DICM' + m + ds)
    open('dicom/done', 'w').close()
PY
[ -f dicom/done ] && rm dicom/done
set +e
raw="--raw-dims $n,$n,$n --raw-type i16le --spacing 1,1,1"
# Peak RSS (MiB) and seconds of one render, or "failed".
measure() {
  local out
  /usr/bin/time -o time.txt -f "%M %e" "$exe" render "$@" --size 512x512 -q >/dev/null 2>&1 || { echo "failed -"; return; }
  out=$(tail -1 time.txt)
  case $out in
    [0-9]*\ [0-9]*) echo "$(( ${out% *} / 1024 )) ${out#* }" ;;
    *) echo "failed -" ;;
  esac
}
echo "| input | file size | peak RSS, in memory (MiB) | peak RSS, --memory-limit $limit (MiB) | out-of-core time (s) | values identical |"
echo "|---|---|---|---|---|---|"
for f in ${MIPCAST_OOC_INPUTS:-big.raw big.nii big.nii.gz big.nrrd bigz.nrrd big.mha bigz.mha dicom}; do
  extra=""
  [ "$f" = big.raw ] && extra=$raw
  size=$(du -sh --apparent-size "$f" | cut -f1)
  rm -f a.npy b.npy
  ram=$(measure "$f" $extra --values a.npy -o a.png)
  ooc=$(measure "$f" $extra --memory-limit "$limit" --values b.npy -o b.png)
  same=no
  [ -f a.npy ] && cmp -s a.npy b.npy && same=yes
  echo "| $f | $size | ${ram% *} | ${ooc% *} | ${ooc#* } | $same |"
done
