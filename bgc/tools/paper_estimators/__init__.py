"""Parameter estimators of the papers, each module named by the machine and paper it serves:
`hx60w_excavator` (the HX60W-2 excavator paper, Section 3) and `swe85_ludv_boom` (the SWE-85 LUDV boom paper,
Section 4).  They work on easily measured data (pressures, link angles); see docs/estimators.md."""
