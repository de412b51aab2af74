# pipelines/cohort.yaml: one recipe for a table of subjects (`medsurf batch`, workflow/Snakefile).
# No input or output here: each row of the table gives its input, and every subject writes
# OUTDIR/SUBJECT.ply and OUTDIR/SUBJECT.report.json. Per-row columns override any parameter
# (`threshold.lower` is the usual one); no stage writes a fixed file (a `render` stage would
# need a `render.output` column). See docs/cohorts.md.
name: cohort
stages:
  - load: {}
  - threshold: { lower: 50, largest_component: true, fill_holes: true }
  - marching_cubes: { surface: mask }
  - denoise: { name: staircase, preset: staircase, max_vars: 20 }
  - denoise: { name: noise, preset: auto, max_vars: 20 }
  - volume_check: { reference: marching_cubes, tolerance: 0.02, on_violation: error }
  - write_ply: { space: ras, binary: true }
