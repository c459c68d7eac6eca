%YAML:1.0
---
M1: !!opencv-matrix
   rows: 100000
   cols: 100000
   dt: d
   data: [ 1 ]
