#!/usr/bin/env python3
"""Writes the small DICOM series of tests/volume_dicom.rs (pydicom) and records what SimpleITK
reads from them (dicom/sitk_reference.json, and NIfTI twins written by SimpleITK).

    pip install pydicom SimpleITK numpy
    python3 tests/data/formats/make_dicom.py

Deterministic: UIDs come from fixed entropy, pixel values from a seeded generator.

Series (each its own folder under dicom/, file names and InstanceNumbers shuffled so that neither
gives the slice order):
* oblique/       8 x 6 x 5 int16, oblique ImageOrientationPatient, PixelSpacing 0.7 (rows) x
                 0.45 (columns), slices 1.3 mm apart along the normal (SliceThickness 2.0 on
                 purpose: it must not be used), per-slice RescaleSlope / RescaleIntercept.
* oblique_rle/   the same voxels and geometry, RLE Lossless (pydicom's encoder), same file names.
* u8_implicit/   uint8, Implicit VR Little Endian, near-axial, no rescale tags.
* s12/           signed, BitsStored 12 in 16 bits, negative values, sagittal.
* two_series/    two series in one folder (3 slices each, MR).
* bad_gap/       4 of 5 equally spaced slices (one missing).
* bad_tilt/      slice positions sheared along the rows (gantry tilt).
* bad_size/      one slice with other Rows / Columns.
* bad_orientation/ one slice turned by 5 degrees in its plane.
* multiframe/    one file with NumberOfFrames = 3.
* not_dicom/     a folder without DICOM files.
* pydicom/       MR_small (64 x 64, from NEMA WG04 via pydicom's test files, MIT) in Explicit
                 VR Little Endian, Explicit VR Big Endian, RLE Lossless and JPEG 2000 Lossless,
                 each in its own folder (they share one SeriesInstanceUID and position), and
                 mr_small.nii.gz: what SimpleITK read from the first (the same as from the
                 big-endian and RLE ones), as NIfTI.

sitk_reference.json holds, for each readable synthetic series, what SimpleITK's
ImageSeriesReader (file order from GetGDCMSeriesFileNames) gives: size, LPS origin, spacing,
direction, the RAS affine diag(-1,-1,1,1) @ [D S | o] and the voxel values (float64, x fastest).
"""
import json
import os
import shutil

import numpy as np
import pydicom
import SimpleITK as sitk
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import (
    CTImageStorage,
    ExplicitVRLittleEndian,
    ImplicitVRLittleEndian,
    MRImageStorage,
    RLELossless,
    generate_uid,
)
from pydicom.valuerep import format_number_as_ds

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "dicom")
PREFIX = "1.2.826.0.1.3680043.8.498."  # pydicom's UID root
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


def uid(*parts):
    return generate_uid(PREFIX, entropy_srcs=["medsurf", *map(str, parts)])


def ds_list(xs):
    return [format_number_as_ds(float(x)) for x in xs]


def rotation(ax, ay, az):
    cx, sx, cy, sy, cz, sz = (np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def slice_file(path, *, series, k, instance, pixels, row_dir, col_dir, position, pixel_spacing,
               modality="CT", description="", signed=True, bits_stored=None, slope=None,
               intercept=None, syntax=ExplicitVRLittleEndian, thickness=2.0, frames=None):
    """One single-frame image file; `pixels` is (rows, columns)."""
    sop_class = CTImageStorage if modality == "CT" else MRImageStorage
    sop = uid(series, "sop", k, path)
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop_class
    meta.MediaStorageSOPInstanceUID = sop
    meta.TransferSyntaxUID = syntax
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = sop
    ds.StudyInstanceUID = uid("study")
    ds.SeriesInstanceUID = uid(series)
    ds.FrameOfReferenceUID = uid("frame")
    ds.Modality = modality
    ds.SeriesDescription = description
    ds.PatientName = "Phantom^Medsurf"
    ds.PatientID = "medsurf-test"
    ds.InstanceNumber = instance
    ds.ImagePositionPatient = ds_list(position)
    ds.ImageOrientationPatient = ds_list(list(row_dir) + list(col_dir))
    ds.PixelSpacing = ds_list(pixel_spacing)
    ds.SliceThickness = format_number_as_ds(thickness)
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    if frames is not None:
        ds.NumberOfFrames = frames
        ds.Rows, ds.Columns = pixels.shape[1:]
    else:
        ds.Rows, ds.Columns = pixels.shape
    bits = pixels.dtype.itemsize * 8
    ds.BitsAllocated = bits
    ds.BitsStored = bits_stored or bits
    ds.HighBit = ds.BitsStored - 1
    ds.PixelRepresentation = 1 if signed else 0
    if slope is not None:
        ds.RescaleSlope = format_number_as_ds(slope)
        ds.RescaleIntercept = format_number_as_ds(intercept)
        ds.RescaleType = "HU" if modality == "CT" else "US"
    if syntax == RLELossless:
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds.PixelData = np.ascontiguousarray(pixels).tobytes()
        ds.compress(RLELossless, np.ascontiguousarray(pixels), encoding_plugin="pydicom",
                    generate_instance_uid=False)
    else:
        ds.PixelData = np.ascontiguousarray(pixels).tobytes()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    ds.save_as(path, enforce_file_format=True, implicit_vr=(syntax == ImplicitVRLittleEndian),
               little_endian=True)


def write_series(folder, name, *, nx, ny, nz, rot, spacing_rc, dz, origin, stored, seed,
                 slopes=None, intercepts=None, skip=(), shear=None, odd_size=None, odd_rot=None,
                 **kw):
    """Writes the slices k of a series (k along the normal) under shuffled names and
    InstanceNumbers. `stored[k]` is (rows, columns). Returns the file names by k."""
    rng = np.random.default_rng(seed)
    names = [f"IM{n:04d}.dcm" for n in rng.permutation(nz) * 7 + 3]
    instances = list(rng.permutation(nz) + 1)
    row_dir, col_dir, normal = rot[:, 0], rot[:, 1], rot[:, 2]
    out = {}
    for k in range(nz):
        if k in skip:
            continue
        pos = np.asarray(origin) + k * dz * normal
        if shear is not None:
            pos = pos + k * shear * row_dir
        pix = stored[k]
        if odd_size is not None and k == odd_size:
            pix = pix[:-1, :]
        rd, cd = row_dir, col_dir
        if odd_rot is not None and k == odd_rot[0]:
            rd, cd = odd_rot[1][:, 0], odd_rot[1][:, 1]
        slice_file(
            os.path.join(folder, names[k]), series=name, k=k, instance=int(instances[k]),
            pixels=pix, row_dir=rd, col_dir=cd, position=pos,
            pixel_spacing=spacing_rc, slope=None if slopes is None else slopes[k],
            intercept=None if intercepts is None else intercepts[k], **kw)
        out[k] = names[k]
    return out


def itk_order(stored, rot, dz):
    """`stored` (slices k at origin + k dz rot[:, 2]) in the order along the DICOM normal
    row x column (ascending), which is the order ITK and medsurf use."""
    normal = np.cross(rot[:, 0], rot[:, 1])
    proj = [k * dz * float(np.dot(rot[:, 2], normal)) for k in range(len(stored))]
    return np.stack([stored[k] for k in np.argsort(proj)])


def sitk_record(folder, series_uid=None):
    reader = sitk.ImageSeriesReader()
    files = reader.GetGDCMSeriesFileNames(folder, series_uid or "")
    reader.SetFileNames(files)
    reader.SetOutputPixelType(sitk.sitkFloat64)
    img = reader.Execute()
    d = np.array(img.GetDirection()).reshape(3, 3)
    lps = np.eye(4)
    lps[:3, :3] = d @ np.diag(img.GetSpacing())
    lps[:3, 3] = img.GetOrigin()
    ras = LPS_TO_RAS @ lps
    arr = sitk.GetArrayFromImage(img)  # (z, y, x): C order is x fastest
    return img, {
        "files_in_sitk_order": [os.path.basename(f) for f in files],
        "size": list(img.GetSize()),
        "origin_lps": list(img.GetOrigin()),
        "spacing": list(img.GetSpacing()),
        "direction": list(img.GetDirection()),
        "affine_ras": [[float(x) + 0.0 for x in row] for row in ras],
        "values": [float(x) for x in arr.flatten()],
    }


def main():
    if os.path.isdir(HERE):
        shutil.rmtree(HERE)
    os.makedirs(HERE)
    ref = {
        "note": "Recorded by SimpleITK %s (ImageSeriesReader, file order from "
                "GetGDCMSeriesFileNames, output float64) from the files pydicom %s wrote; "
                "see make_dicom.py." % (sitk.Version.VersionString(), pydicom.__version__),
        "series": {},
    }

    # --- oblique int16 with per-slice rescale (and its RLE twin)
    nx, ny, nz = 8, 6, 5
    rng = np.random.default_rng(13)
    stored = rng.integers(-900, 2500, size=(nz, ny, nx)).astype(np.int16)
    rot = rotation(0.35, -0.6, 1.1)
    slopes = [0.5, 0.5, 0.25, 1.0, 2.0]
    inters = [-1024.0, -1000.0, -1024.0, 0.0, -512.5]
    common = dict(nx=nx, ny=ny, nz=nz, rot=rot, spacing_rc=(0.7, 0.45), dz=1.3,
                  origin=(-12.5, 30.25, 44.0), stored=stored, slopes=slopes, intercepts=inters)
    write_series(os.path.join(HERE, "oblique"), "oblique", seed=1, description="oblique int16",
                 **common)
    write_series(os.path.join(HERE, "oblique_rle"), "oblique_rle", seed=1,
                 description="oblique int16 RLE", syntax=RLELossless, **common)
    _, rec = sitk_record(os.path.join(HERE, "oblique"))
    # pydicom's own view of the same voxels, slice k = position order
    expect = np.stack([stored[k] * slopes[k] + inters[k] for k in range(nz)])
    assert np.allclose(np.array(rec["values"]).reshape(nz, ny, nx), expect)
    ref["series"]["oblique"] = rec
    # GDCM (in SimpleITK 2.5) refuses pydicom's RLE of images this small ("Failed to change to
    # Implicit Transfer Syntax"), so the RLE twin is checked against the uncompressed record;
    # pydicom's decoder confirms that it holds the same stored values.
    for n in os.listdir(os.path.join(HERE, "oblique_rle")):
        rle = pydicom.dcmread(os.path.join(HERE, "oblique_rle", n))
        same = pydicom.dcmread(os.path.join(HERE, "oblique", n))
        assert rle.file_meta.TransferSyntaxUID == RLELossless
        assert np.array_equal(rle.pixel_array, same.pixel_array)
        assert rle.ImagePositionPatient == same.ImagePositionPatient

    # --- uint8, implicit VR, near-axial, no rescale
    rot8 = rotation(0.0, 0.0, 0.05)
    st8 = np.random.default_rng(8).integers(0, 256, size=(4, 5, 7)).astype(np.uint8)
    write_series(os.path.join(HERE, "u8_implicit"), "u8", nx=7, ny=5, nz=4, rot=rot8,
                 spacing_rc=(1.5, 1.25), dz=3.0, origin=(100.0, -50.0, -20.0), stored=st8,
                 seed=3, signed=False, syntax=ImplicitVRLittleEndian, modality="MR",
                 description="uint8 implicit")
    _, rec = sitk_record(os.path.join(HERE, "u8_implicit"))
    assert np.allclose(np.array(rec["values"]).reshape(4, 5, 7), st8)
    ref["series"]["u8_implicit"] = rec

    # --- signed 12-bit in 16, sagittal (rows along +y (posterior), columns along -z)
    sag = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], np.cross([0.0, 1.0, 0.0], [0.0, 0.0, -1.0])])
    st12 = np.random.default_rng(12).integers(-2048, 2048, size=(3, 4, 6)).astype(np.int16)
    write_series(os.path.join(HERE, "s12"), "s12", nx=6, ny=4, nz=3, rot=sag,
                 spacing_rc=(0.9, 1.1), dz=2.2, origin=(-40.0, 10.0, 70.0), stored=st12,
                 seed=4, bits_stored=12, modality="MR", description="signed 12 bit",
                 slopes=[1.0] * 3, intercepts=[0.0] * 3)
    _, rec = sitk_record(os.path.join(HERE, "s12"))
    assert np.allclose(np.array(rec["values"]).reshape(3, 4, 6), st12)
    ref["series"]["s12"] = rec

    # --- two series in one folder
    two = os.path.join(HERE, "two_series")
    sa = np.random.default_rng(21).integers(0, 1000, size=(3, 4, 5)).astype(np.int16)
    sb = np.random.default_rng(22).integers(0, 1000, size=(3, 4, 5)).astype(np.int16)
    write_series(two, "t1", nx=5, ny=4, nz=3, rot=np.eye(3), spacing_rc=(1.0, 1.0), dz=2.0,
                 origin=(0.0, 0.0, 0.0), stored=sa, seed=5, modality="MR",
                 description="T1 axial")
    # other names than t1's (the seed gives the same permutation pattern)
    rot_sag = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    names = write_series(os.path.join(HERE, "tmp_t2"), "t2", nx=5, ny=4, nz=3, rot=rot_sag,
                         spacing_rc=(0.8, 0.8), dz=4.0, origin=(-10.0, 0.0, 5.0), stored=sb,
                         seed=6, modality="MR", description="T2 sagittal")
    for k, n in names.items():
        shutil.move(os.path.join(HERE, "tmp_t2", n), os.path.join(two, "t2_" + n))
    os.rmdir(os.path.join(HERE, "tmp_t2"))
    # t2's slices go along -normal as written: ITK reverses them
    for s, arr in [("t1", sa), ("t2", itk_order(sb, rot_sag, 4.0))]:
        _, rec = sitk_record(two, uid(s))
        assert np.allclose(np.array(rec["values"]).reshape(3, 4, 5), arr)
        rec["series_uid"] = uid(s)
        ref["series"]["two_series/" + s] = rec

    # --- bad series
    sb5 = np.random.default_rng(31).integers(0, 1000, size=(5, 4, 5)).astype(np.int16)
    base = dict(nx=5, ny=4, nz=5, rot=rotation(0.1, 0.2, 0.3), spacing_rc=(1.0, 1.0), dz=2.0,
                origin=(0.0, 0.0, 0.0), stored=sb5)
    gap = write_series(os.path.join(HERE, "bad_gap"), "gap", seed=7, skip=(2,), **base)
    ref["bad_gap_neighbours"] = [gap[1], gap[3]]
    write_series(os.path.join(HERE, "bad_tilt"), "tilt", seed=8, shear=0.5, **base)
    odd = write_series(os.path.join(HERE, "bad_size"), "size", seed=9, odd_size=3, **base)
    ref["bad_size_file"] = odd[3]
    turned = base["rot"] @ rotation(0.0, 0.0, np.radians(5.0))
    odd = write_series(os.path.join(HERE, "bad_orientation"), "orientation", seed=10,
                       odd_rot=(2, turned), **base)
    ref["bad_orientation_file"] = odd[2]

    # --- one multi-frame file
    mf = np.random.default_rng(41).integers(0, 100, size=(3, 4, 5)).astype(np.int16)
    slice_file(os.path.join(HERE, "multiframe", "MF.dcm"), series="mf", k=0, instance=1,
               pixels=mf, row_dir=(1, 0, 0), col_dir=(0, 1, 0), position=(0, 0, 0),
               pixel_spacing=(1, 1), frames=3)

    # --- not DICOM
    os.makedirs(os.path.join(HERE, "not_dicom"))
    with open(os.path.join(HERE, "not_dicom", "notes.txt"), "w") as f:
        f.write("This folder holds no DICOM file (tests/volume_dicom.rs).\n")

    # --- MR_small from pydicom's test files, each variant in its own folder
    src = os.path.join(os.path.dirname(pydicom.__file__), "data", "test_files")
    for name in ["MR_small.dcm", "MR_small_bigendian.dcm", "MR_small_RLE.dcm",
                 "MR_small_jp2klossless.dcm"]:
        folder = os.path.join(HERE, "pydicom", name[:-4].lower())
        os.makedirs(folder)
        shutil.copyfile(os.path.join(src, name), os.path.join(folder, name))
    img, _ = sitk_record(os.path.join(HERE, "pydicom", "mr_small"))
    arr = sitk.GetArrayFromImage(img)
    for other in ["mr_small_rle", "mr_small_bigendian"]:
        o, _ = sitk_record(os.path.join(HERE, "pydicom", other))
        assert np.array_equal(arr, sitk.GetArrayFromImage(o)), other
    assert np.array_equal(arr, np.round(arr)) and abs(arr).max() < 32768
    sitk.WriteImage(sitk.Cast(img, sitk.sitkInt16), os.path.join(HERE, "pydicom", "mr_small.nii.gz"))

    with open(os.path.join(HERE, "sitk_reference.json"), "w") as f:
        json.dump(ref, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
