# pipelines/labels.yaml: one closed surface per label of a label map, the interfaces between
# touching labels shared (the same vertices and triangles in both labels' files).
#
#   cargo run --release -- run pipelines/labels.yaml --input LABELS.nii.gz --output DIR/label_{label}.ply
#
# writes DIR/label_<N>.ply for every non-zero label and DIR/label.report.json (per label after
# each stage: voxels, voxel volume, mesh volume, faces, closed / manifold, self-intersections),
# and the picture sheet out/labels/labels.png (the labels in colour, outside and cut open; its
# path is the render stage's, relative to this file: `--set render.output=/abs/DIR/labels.png`
# moves it).
# Marching tetrahedra over the label map (medsurf::surface::labels), then the staircase and
# noise passes run jointly over all interfaces (medsurf::denoise::joint): every vertex moves once
# for all the labels that use it, the seams where three labels meet are smoothed along
# themselves first and then held, and each label's volume is restored; the volume check holds for every label.
# The default input is the bundled MNI tissue classes (three labels, 2 mm; several minutes).
name: labels
input: ../samples/mni_tissue_labels_2mm.nii.gz
output: ../out/labels/label_{label}.ply
stages:
  - load: { xform: auto }
  - threshold: { labels: all }
  - marching_cubes: {}
  - denoise: { name: staircase, preset: staircase, max_vars: 20 }
  - denoise: { name: noise, preset: noise, max_vars: 20 }
  - volume_check: { reference: marching_cubes, tolerance: 0.03, on_violation: error }
  - render: { output: ../out/labels/labels.png }
  - write_ply: { space: ras, binary: true }
