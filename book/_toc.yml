# Table of contents of the tpf book (jb-book format).
format: jb-book
root: index
chapters:
  - file: 01_introduction
  - file: 02_modelling
  - file: 03_discretisation
  - file: 04_virtual_rig
  - file: 05_identification
  - file: 06_tracking
  - file: 06b_paper_difference
  - file: 07_kalman
  - file: 08_beyond
  - file: 09_limits_antagonistic
  - file: 10_predictive
  - file: 11_other_rigs
  - file: appendix_faults
  - file: appendix_reproducibility
  - file: appendix_virtual_rig
  - file: api
