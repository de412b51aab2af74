#!/usr/bin/env python3
"""Writes the small MetaImage / NRRD test files of tests/volume_formats.rs, each good one with a
NIfTI twin (same voxels, same RAS world affine, written by nibabel), plus crafted bad files.

    pip install SimpleITK pynrrd nibabel numpy
    python3 tests/data/formats/make_formats.py

Running it again gives the same voxels and headers (pynrrd stamps the date in a comment). The volumes are 12 x 10 x 8 (x, y, z)
with a blob whose intensity falls off with the distance from an off-centre point (so that a
flipped axis would move the surface), threshold 600 in the tests.

Conventions checked here, once, against the writers:
* ITK / SimpleITK world is LPS; the RAS affine is diag(-1, -1, 1) @ [D S | o].
* SimpleITK writes MetaImage `TransformMatrix` so that the direction of voxel axis j
  (column j of GetDirection()) is TransformMatrix[3j:3j+3] (asserted below).
"""
import gzip
import os
import zlib

import nibabel as nib
import nrrd
import numpy as np
import SimpleITK as sitk

HERE = os.path.dirname(os.path.abspath(__file__))
NX, NY, NZ = 12, 10, 8
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


def out(name):
    return os.path.join(HERE, name)


def blob(dtype=np.int16):
    """Array (x, y, z): 1000 - 120 * distance (in voxels) from (5.2, 4.6, 3.7)."""
    x, y, z = np.meshgrid(np.arange(NX), np.arange(NY), np.arange(NZ), indexing="ij")
    d = np.sqrt((x - 5.2) ** 2 + (y - 4.6) ** 2 + ((z - 3.7) * 1.1) ** 2)
    v = 1000.0 - 120.0 * d
    if np.issubdtype(dtype, np.integer):
        v = np.round(v)
    return v.astype(dtype)


def rotation(ax, ay, az):
    cx, sx, cy, sy, cz, sz = (np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def lps_affine(direction, spacing, origin):
    a = np.eye(4)
    a[:3, :3] = np.asarray(direction) @ np.diag(spacing)
    a[:3, 3] = origin
    return a


def twin(name, data_xyz, ras_affine):
    img = nib.Nifti1Image(np.asarray(data_xyz), ras_affine)
    img.header.set_sform(ras_affine, code=1)
    img.header.set_qform(ras_affine, code=1)
    nib.save(img, out(name))


def sitk_image(data_xyz, direction, spacing, origin):
    img = sitk.GetImageFromArray(np.ascontiguousarray(np.transpose(data_xyz, (2, 1, 0))))
    img.SetDirection([float(x) for x in np.asarray(direction).flatten()])
    img.SetSpacing([float(s) for s in spacing])
    img.SetOrigin([float(o) for o in origin])
    return img


def write_mhd_header(path, fields):
    with open(path, "w", newline="\n") as f:
        for k, v in fields:
            f.write(f"{k} = {v}\n")


def mhd_fields(ndims, dims, etype, spacing, origin, tm, extra=(), datafile="LOCAL"):
    fields = [
        ("ObjectType", "Image"),
        ("NDims", str(ndims)),
        ("BinaryData", "True"),
    ]
    fields += list(extra)
    fields += [
        ("TransformMatrix", " ".join(repr(float(x)) for x in tm)),
        ("Offset", " ".join(repr(float(x)) for x in origin)),
        ("ElementSpacing", " ".join(repr(float(x)) for x in spacing)),
        ("DimSize", " ".join(str(d) for d in dims)),
        ("ElementType", etype),
        ("ElementDataFile", datafile),
    ]
    return fields


def vec(v, sep=","):
    """A NRRD vector `(x,y,z)` with full precision."""
    return "(" + sep.join(repr(float(x)) for x in v) + ")"


def raw_bytes(data_xyz, dtype):
    """x-fastest bytes of the array in the given numpy dtype (which sets the byte order)."""
    return np.asarray(data_xyz).astype(dtype).flatten(order="F").tobytes()


def main():
    ident = np.eye(3)
    sp = (0.8, 0.9, 1.2)
    org = (10.0, -20.0, 5.0)
    v16 = blob(np.int16)
    v32 = blob(np.float32)

    # --- MetaImage written by SimpleITK
    img = sitk_image(v16, ident, sp, org)
    sitk.WriteImage(img, out("sphere_i16.mha"), useCompression=False)
    sitk.WriteImage(img, out("sphere_i16_zlib.mha"), useCompression=True)
    twin("sphere_i16.nii.gz", v16, LPS_TO_RAS @ lps_affine(ident, sp, org))

    img = sitk_image(v32, ident, (1.0, 1.1, 0.7), (-3.0, 4.0, 60.0))
    sitk.WriteImage(img, out("sphere_f32.mhd"), useCompression=False)
    sitk.WriteImage(img, out("sphere_f32_zraw.mhd"), useCompression=True)
    twin("sphere_f32.nii.gz", v32, LPS_TO_RAS @ lps_affine(ident, (1.0, 1.1, 0.7), (-3.0, 4.0, 60.0)))

    rot = rotation(0.3, -0.5, 0.9)  # not symmetric
    osp, oorg = (0.7, 1.3, 0.9), (-15.5, 22.25, -8.0)
    img = sitk_image(v16, rot, osp, oorg)
    sitk.WriteImage(img, out("sphere_oblique.mha"), useCompression=True)
    twin("sphere_oblique.nii.gz", v16, LPS_TO_RAS @ lps_affine(rot, osp, oorg))
    # The convention, asserted: direction column j == TransformMatrix[3j:3j+3].
    with open(out("sphere_oblique.mha"), "rb") as f:
        head = f.read(2000).split(b"ElementDataFile")[0].decode()
    tm = [float(x) for x in head.split("TransformMatrix = ")[1].splitlines()[0].split()]
    got = sitk.ReadImage(out("sphere_oblique.mha")).GetDirection()
    d = np.array(got).reshape(3, 3)
    for j in range(3):
        assert np.allclose(d[:, j], tm[3 * j : 3 * j + 3]), (d, tm)
    assert not np.allclose(d, d.T)

    # --- MetaImage crafted: big-endian, MET_ types, HeaderSize, 4D
    tmo = rot.T.flatten()  # TransformMatrix as ITK writes it (column j = axis j direction)
    write_mhd_header(
        out("sphere_be.mha"),
        mhd_fields(3, (NX, NY, NZ), "MET_SHORT", osp, oorg, tmo, extra=[("BinaryDataByteOrderMSB", "True")]),
    )
    with open(out("sphere_be.mha"), "ab") as f:
        f.write(raw_bytes(v16, ">i2"))
    twin("sphere_be.nii.gz", v16, LPS_TO_RAS @ lps_affine(rot, osp, oorg))

    # MET_INT, big-endian via ElementByteOrderMSB, HeaderSize = 64 in a separate .raw
    write_mhd_header(
        out("sphere_headersize.mhd"),
        mhd_fields(3, (NX, NY, NZ), "MET_INT", sp, org, ident.flatten(),
                   extra=[("ElementByteOrderMSB", "True"), ("HeaderSize", "64")],
                   datafile="sphere_headersize.raw"),
    )
    with open(out("sphere_headersize.raw"), "wb") as f:
        f.write(b"\xab" * 64 + raw_bytes(v16, ">i4"))
    # MET_DOUBLE, HeaderSize = -1 (data at the end of the file, after junk)
    write_mhd_header(
        out("sphere_tail.mhd"),
        mhd_fields(3, (NX, NY, NZ), "MET_DOUBLE", sp, org, ident.flatten(),
                   extra=[("HeaderSize", "-1")], datafile="sphere_tail.raw"),
    )
    with open(out("sphere_tail.raw"), "wb") as f:
        f.write(b"junk" * 25 + raw_bytes(v16, "<f8"))
    twin("sphere_i16_b.nii.gz", v16, LPS_TO_RAS @ lps_affine(ident, sp, org))

    # 4D, two frames: frame 0 is the negative, frame 1 the blob (MET_USHORT after an offset)
    vu = (v16.astype(np.int32) + 1000).astype(np.uint16)
    both = np.stack([2000 - vu, vu], axis=3)
    tm4 = np.eye(4)
    tm4[:3, :3] = rot.T
    write_mhd_header(
        out("sphere_4d.mha"),
        mhd_fields(4, (NX, NY, NZ, 2), "MET_USHORT", tuple(osp) + (1.0,), tuple(oorg) + (0.0,),
                   tm4.flatten(), extra=[("CompressedData", "True")]),
    )
    comp = zlib.compress(raw_bytes(both, "<u2"))
    with open(out("sphere_4d.mha"), "rb") as f:
        hdr = f.read()
    hdr = hdr.replace(b"CompressedData = True\n", b"CompressedData = True\nCompressedDataSize = %d\n" % len(comp))
    with open(out("sphere_4d.mha"), "wb") as f:
        f.write(hdr + comp)
    twin("sphere_4d_frame1.nii.gz", vu, LPS_TO_RAS @ lps_affine(rot, osp, oorg))

    # --- NRRD written by SimpleITK (LPS, oblique, gzip)
    img = sitk_image(v16, rot, osp, oorg)
    sitk.WriteImage(img, out("sphere_sitk.nrrd"), useCompression=True)
    # twin: sphere_oblique.nii.gz

    # --- NRRD written by pynrrd
    def nrrd_header(space, direction_cols, origin, **kw):
        h = {
            "space": space,
            "space directions": np.asarray(direction_cols, dtype=float).T,  # one row per axis
            "space origin": np.asarray(origin, dtype=float),
            "kinds": ["domain", "domain", "domain"],
        }
        h.update(kw)
        return h

    cols = rot @ np.diag(osp)
    # raw, LPS
    nrrd.write(out("sphere_lps_raw.nrrd"), v16, nrrd_header("left-posterior-superior", cols, oorg, encoding="raw"))
    # gzip, RAS: the same world placement written in RAS
    ras_cols = np.diag([-1, -1, 1]) @ cols
    ras_org = np.diag([-1, -1, 1]) @ np.asarray(oorg)
    nrrd.write(out("sphere_ras_gzip.nrrd"), v32, nrrd_header("right-anterior-superior", ras_cols, ras_org, encoding="gzip"))
    twin("sphere_oblique_f32.nii.gz", v32, LPS_TO_RAS @ lps_affine(rot, osp, oorg))
    # detached .nhdr + .raw, LAS, big-endian
    las_cols = np.diag([-1, 1, 1]) @ ras_cols
    las_org = np.diag([-1, 1, 1]) @ ras_org
    nrrd.write(out("sphere_las_detached.nhdr"), v16.astype(">i2"),
               nrrd_header("left-anterior-superior", las_cols, las_org, encoding="raw"),
               detached_header=True)
    # a leading vector axis (2 components, interleaved): frame 1 is the blob
    channels = np.stack([-v16, v16], axis=0)
    h = nrrd_header("left-posterior-superior", cols, oorg, encoding="gzip")
    h["space directions"] = np.vstack([np.full(3, np.nan), cols.T])
    h["kinds"] = ["vector", "domain", "domain", "domain"]
    nrrd.write(out("sphere_vector.nrrd"), channels, h)
    # no space directions: spacings only (ITK: identity direction in LPS, origin 0)
    nrrd.write(out("sphere_spacings.nrrd"), v16, {"encoding": "raw", "spacings": [0.8, 0.9, 1.2]})
    twin("sphere_spacings.nii.gz", v16, LPS_TO_RAS @ lps_affine(ident, (0.8, 0.9, 1.2), (0, 0, 0)))
    # hand-written: line skip + byte skip in a detached raw file, ascii encoding
    with open(out("sphere_skips.nhdr"), "w", newline="\n") as f:
        f.write("NRRD0004\n# hand-written\ntype: int16\ndimension: 3\nspace: left-posterior-superior\n"
                f"sizes: {NX} {NY} {NZ}\n"
                "space directions: " + " ".join(vec(c) for c in cols.T) + "\n"
                "space origin: " + vec(oorg) + "\n"
                "kinds: domain domain domain\nendian: little\nencoding: raw\n"
                "line skip: 2\nbyte skip: 5\ndata file: sphere_skips.dat\n")
    with open(out("sphere_skips.dat"), "wb") as f:
        f.write(b"first line\nsecond\n12345" + raw_bytes(v16, "<i2"))
    with open(out("sphere_ascii.nrrd"), "w", newline="\n") as f:
        f.write("NRRD0005\ntype: short\ndimension: 3\nspace: LPS\n"
                f"sizes: {NX} {NY} {NZ}\n"
                "space directions: " + " ".join(vec(c, ", ") for c in cols.T) + "\n"
                "space origin: " + vec(oorg, ", ") + "\n"
                "encoding: ascii\nkey:=value: with a colon\n\n")
        flat = np.asarray(v16).flatten(order="F")
        for i in range(0, len(flat), NX):
            f.write(" ".join(str(int(x)) for x in flat[i : i + NX]) + "\n")

    # --- bad files
    good = open(out("sphere_i16.mha"), "rb").read()
    open(out("bad_truncated.mha"), "wb").write(good[: len(good) - 500])
    write_mhd_header(out("bad_sizes.mhd"), mhd_fields(3, (NX, NY, NZ - 1), "MET_SHORT", sp, org, ident.flatten(),
                                                      datafile="bad_sizes.raw"))
    open(out("bad_sizes.raw"), "wb").write(raw_bytes(v16, "<i2"))
    write_mhd_header(out("bad_type.mha"), mhd_fields(3, (2, 2, 2), "MET_COMPLEX_FLOAT", sp, org, ident.flatten()))
    with open(out("bad_type.mha"), "ab") as f:
        f.write(b"\0" * 64)
    write_mhd_header(out("bad_channels.mha"), mhd_fields(3, (2, 2, 2), "MET_UCHAR", sp, org, ident.flatten(),
                                                         extra=[("ElementNumberOfChannels", "3")]))
    with open(out("bad_channels.mha"), "ab") as f:
        f.write(b"\0" * 24)
    write_mhd_header(out("bad_huge.mha"), mhd_fields(3, (10000, 10000, 10000), "MET_UCHAR", sp, org, ident.flatten()))
    with open(out("bad_huge.mha"), "ab") as f:
        f.write(b"\0" * 24)
    write_mhd_header(out("bad_missing.mhd"), mhd_fields(3, (2, 2, 2), "MET_UCHAR", sp, org, ident.flatten(),
                                                        datafile="no_such_file.raw"))
    write_mhd_header(out("bad_direction.mha"), mhd_fields(3, (2, 2, 2), "MET_UCHAR", sp, org, [1, 0, 0, 1, 0, 0, 0, 0, 1]))
    with open(out("bad_direction.mha"), "ab") as f:
        f.write(b"\0" * 8)
    good = open(out("sphere_lps_raw.nrrd"), "rb").read()
    open(out("bad_truncated.nrrd"), "wb").write(good[: len(good) - 300])
    open(out("bad_type.nrrd"), "wb").write(good.replace(b"type: int16", b"type: complex"))
    open(out("bad_bzip2.nrrd"), "wb").write(good.replace(b"encoding: raw", b"encoding: bzip2"))
    gz = open(out("sphere_ras_gzip.nrrd"), "rb").read()
    cut = gz.index(b"\n\n") + 2
    open(out("bad_gzip.nrrd"), "wb").write(gz[: cut + 40] + b"\xff" * 40 + gz[cut + 80 :])
    hdr = open(out("sphere_las_detached.nhdr"), "rb").read()
    open(out("bad_sizes.nhdr"), "wb").write(hdr.replace(b"sizes: 12 10 8", b"sizes: 12 10 9"))
    open(out("bad_magic.nrrd"), "wb").write(b"NRRD?\ntype: short\n\n")


if __name__ == "__main__":
    main()
