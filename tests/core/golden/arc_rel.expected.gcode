; gcodemag-processed by gcodemag 0.1.0; map arc_rel.toml; profile sandraw-s180 (coil lines end in '; gcodemag'; run with --reprocess to redo)
M5 ; gcodemag: start, coil off before the first extrusion
G21
G91
M83
G1 X10 Y0 Z0.2 F3000
M3 S255 ; gcodemag: N, region "east"
G3 X-1.471 Y5.221 I-10 J0 E0.5494 F1200 ; gcodemag-split 1/4 of: G3 X-10 Y10 I-10 J0 E1.5708 F1200
M5 ; gcodemag: off, region "ring"
G3 X-3.308 Y3.308 I-8.529 J-5.221 E0.472 ; gcodemag-split 2/4
M3 S255 ; gcodemag: N, region "east"
G3 X-0.221 Y0.131 I-5.221 J-8.529 E0.0258 ; gcodemag-split 3/4
M4 S255 ; gcodemag: S, default
G3 X-5 Y1.34 I-5 J-8.66 E0.5236 ; gcodemag-split 4/4
G1 X-10 Y0 E1 ; relative
M5 ; gcodemag: after the last extrusion
G90
G2 X0 Y20 R10 E1.0
