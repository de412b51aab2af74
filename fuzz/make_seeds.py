#!/usr/bin/env python3
"""Writes the starting corpus of every fuzz target into fuzz/seeds/<target>/ (see
docs/reliability.md): small valid files of each format, made from the repository's test data
(shrunk to a few voxels) and written here, in the input layout of fuzz/harness.rs. Python 3
standard library only. The fuzzers grow fuzz/corpus/ from these; `cargo fuzz cmin` keeps it
small.

    python3 fuzz/make_seeds.py
"""
import gzip
import os
import struct

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "fuzz", "seeds")


def put(target, name, data):
    d = os.path.join(OUT, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


def read(rel):
    with open(os.path.join(ROOT, rel), "rb") as f:
        return f.read()


def detached(head, raw):
    """fuzz/harness.rs split_detached: u16 LE header length, header, data file."""
    return struct.pack("<H", len(head)) + head + raw


# ------------------------------------------------------------------ NIfTI
def shrink1(hdr_and_data, dims, endian, bpv, vox_offset=352):
    """A NIfTI-1 file of the header (with its extension area) and the first voxels for `dims`."""
    b = bytearray(hdr_and_data[:vox_offset])
    nd = len(dims)
    struct.pack_into(endian + "8h", b, 40, nd, *(list(dims) + [1] * (7 - nd)))
    n = 1
    for d in dims:
        n *= d
    return bytes(b) + hdr_and_data[vox_offset:vox_offset + n * bpv]


standard = gzip.decompress(read("tests/data/volumes/standard.nii.gz"))
anat = read("tests/data/volumes/anatomical.nii")
aniso = gzip.decompress(read("tests/data/volumes/aniso_vox.nii.gz"))
nifti2 = gzip.decompress(read("tests/data/volumes/example_nifti2.nii.gz"))

nii = {
    "standard_u8": standard,
    "anatomical_be_i16": shrink1(anat, (3, 3, 2), ">", 2),
    "aniso_oblique_i16": shrink1(aniso, (3, 2, 2), "<", 2),
}
# NIfTI-2 with its extension area (vox_offset 608), 2 x 2 x 2 x 2 int16.
b = bytearray(nifti2[:608])
struct.pack_into("<8q", b, 16, 4, 2, 2, 2, 2, 1, 1, 1)
nii["nifti2_4d_ext"] = bytes(b) + nifti2[608:608 + 32]
# sform and qform that disagree (qform code 1, a rotated quaternion).
b = bytearray(standard)
struct.pack_into("<hh", b, 252, 1, 2)
struct.pack_into("<6f", b, 256, 0.0, 0.0, 0.3826834, 5.0, -3.0, 1.0)
nii["sform_qform_differ"] = bytes(b)
# One header extension (esize 32, ecode 6) before the data.
b = bytearray(standard[:348])
struct.pack_into("<f", b, 108, 352.0 + 32)
ext = bytes([1, 0, 0, 0]) + struct.pack("<ii", 32, 6) + b"comment\0".ljust(24, b"\0")
nii["with_extension"] = bytes(b) + ext + standard[352:]
for name, data in nii.items():
    put("nifti", name, data)
    put("nifti_gz", name + "_deflated", b"\x00" + data)
for rel in [
    "tests/data/volumes/standard.nii.gz",
    "tests/data/formats/sphere_i16.nii.gz",
    "tests/data/formats/sphere_be.nii.gz",
    "tests/data/formats/sphere_4d_frame1.nii.gz",
]:
    put("nifti_gz", os.path.basename(rel), b"\x01" + read(rel))

# ------------------------------------------------------------------ MetaImage, NRRD
FORMATS = "tests/data/formats/"


def rename_data_file(head, key):
    lines = head.split(b"\n")
    out = []
    for line in lines:
        if line.lower().startswith(key):
            sep = b" = " if key == b"elementdatafile" else b": "
            line = line[: line.index(sep)] + sep + b"x.raw"
        out.append(line)
    return b"\n".join(out)


for name in sorted(os.listdir(os.path.join(ROOT, FORMATS))):
    path = FORMATS + name
    stem, ext = os.path.splitext(name)
    if ext == ".mha":
        put("metaimage", stem, detached(read(path), b""))
    elif ext == ".nrrd":
        put("nrrd", stem, detached(read(path), b""))
    elif ext in (".mhd", ".nhdr"):
        head = read(path)
        key = b"elementdatafile" if ext == ".mhd" else b"data file"
        want = None
        for line in head.split(b"\n"):
            if line.lower().startswith(key):
                want = line.split(b"=" if ext == ".mhd" else b":", 1)[1].strip().decode()
        data_path = os.path.join(ROOT, FORMATS, want) if want else None
        raw = read(FORMATS + want) if data_path and os.path.exists(data_path) else b""
        put("metaimage" if ext == ".mhd" else "nrrd", stem, detached(rename_data_file(head, key), raw))

# ------------------------------------------------------------------ DICOM
def series(by_file, files):
    """fuzz/harness.rs split_series: mode byte, then u16 LE length + bytes for every file but
    the last, then the last file."""
    out = bytes([(len(files) - 1) | (4 if by_file else 0)])
    for i, f in enumerate(files):
        if i + 1 < len(files):
            out += struct.pack("<H", len(f))
        out += f
    return out


DICOM = "tests/data/formats/dicom/"
for name in sorted(os.listdir(os.path.join(ROOT, DICOM))):
    d = os.path.join(ROOT, DICOM, name)
    if not os.path.isdir(d):
        continue
    for sub, _, names in sorted(os.walk(d)):
        dcm = sorted(n for n in names if n.endswith(".dcm"))
        if not dcm:
            continue
        rel = os.path.relpath(sub, os.path.join(ROOT, DICOM)).replace(os.sep, "_")
        # At most four files, the first ones in name order (two of each series of two_series).
        if name == "two_series":
            dcm = dcm[:2] + dcm[3:5]
        files = [read(os.path.relpath(os.path.join(sub, n), ROOT)) for n in dcm[:4]]
        put("dicom", rel, series(False, files))
        put("dicom", rel + "_by_file", series(True, files[:1]))

# ------------------------------------------------------------------ meshes
TETRA_V = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
TETRA_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


def ply_header(fmt, vtype, itype, extra=b"", nv=4, nf=4):
    return (b"ply\nformat " + fmt + b" 1.0\ncomment SPACE=RAS\n"
            + b"element vertex %d\nproperty %s x\nproperty %s y\nproperty %s z\n" % (nv, vtype, vtype, vtype)
            + b"element face %d\nproperty list uchar %s vertex_indices\n" % (nf, itype)
            + extra + b"end_header\n")


ascii_body = b"".join(b"%g %g %g\n" % v for v in TETRA_V) + b"".join(b"3 %d %d %d\n" % f for f in TETRA_F)
put("ply", "tetra_ascii", ply_header(b"ascii", b"float", b"int") + ascii_body)
for fmt, e in [(b"binary_little_endian", "<"), (b"binary_big_endian", ">")]:
    body = b"".join(struct.pack(e + "3d", *v) for v in TETRA_V)
    body += b"".join(struct.pack(e + "B3i", 3, *f) for f in TETRA_F)
    put("ply", "tetra_" + fmt.decode(), ply_header(fmt, b"double", b"int") + body)
# An extra element with a property, and an element without properties.
extra = b"element material 2\nproperty uchar red\nelement empty 3\n"
body = b"".join(struct.pack("<3f", *v) for v in TETRA_V)
body += b"".join(struct.pack("<B3I", 3, *f) for f in TETRA_F) + b"\x01\x02"
put("ply", "tetra_extra_elements", ply_header(b"binary_little_endian", b"float", b"uint", extra) + body)
# A quad (fan-triangulated) in ASCII.
quad = (b"ply\nformat ascii 1.0\nelement vertex 5\nproperty double x\nproperty double y\nproperty double z\n"
        b"element face 5\nproperty list uchar int vertex_indices\nend_header\n"
        b"0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1\n4 0 3 2 1\n3 0 1 4\n3 1 2 4\n3 2 3 4\n3 3 0 4\n")
put("ply", "pyramid_quad_ascii", quad)

obj = b"# tetra\n" + b"".join(b"v %g %g %g\n" % v for v in TETRA_V)
put("obj", "tetra", obj + b"".join(b"f %d %d %d\n" % tuple(i + 1 for i in f) for f in TETRA_F))
put("obj", "tetra_slashes_negative", obj + b"vn 0 0 1\nvt 0 0\nf 1/1/1 3/1/1 2/1/1\nf -4//1 -3//1 -1//1\nf 1 4 3\nf 2 3 4\n")
put("obj", "pyramid_quad", b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0.5 0.5 1\nf 1 4 3 2\nf 1 2 5\nf 2 3 5\nf 3 4 5\nf 4 1 5\n")

off = b"OFF\n4 4 6\n" + b"".join(b"%g %g %g\n" % v for v in TETRA_V) + b"".join(b"3 %d %d %d\n" % f for f in TETRA_F)
put("off", "tetra", off)
put("off", "tetra_comments_colours", b"# c\nCOFF 4 4 0\n" + b"".join(b"%g %g %g 255 0 0 255\n" % v for v in TETRA_V)
    + b"".join(b"3 %d %d %d 1 2 3\n" % f for f in TETRA_F))

def stl_ascii():
    s = b"solid tetra\n"
    for f in TETRA_F:
        s += b"facet normal 0 0 0\nouter loop\n"
        for i in f:
            s += b"vertex %g %g %g\n" % TETRA_V[i]
        s += b"endloop\nendfacet\n"
    return s + b"endsolid tetra\n"


put("stl", "tetra_ascii", stl_ascii())
binary = b"solid but binary".ljust(80, b" ") + struct.pack("<I", 4)
for f in TETRA_F:
    binary += struct.pack("<3f", 0, 0, 0) + b"".join(struct.pack("<3f", *TETRA_V[i]) for i in f) + b"\0\0"
put("stl", "tetra_binary", binary)

# ------------------------------------------------------------------ pipelines
for name in sorted(os.listdir(os.path.join(ROOT, "pipelines"))):
    put("pipeline_yaml", name, read("pipelines/" + name))
put("pipeline_yaml", "minimal.yaml", b"name: m\ninput: a.nii\noutput: b.ply\nstages:\n  - load: {}\n"
    b"  - threshold: { lower: 1 }\n  - marching_cubes: {}\n  - denoise: { preset: staircase }\n"
    b"  - volume_check: { tolerance: 0.01 }\n  - render: { output: s.png }\n  - write_ply: {}\n")
print("seeds written to", OUT)
