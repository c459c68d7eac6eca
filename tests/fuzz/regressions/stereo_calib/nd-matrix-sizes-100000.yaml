%YAML:1.0
---
M1: !!opencv-nd-matrix
   sizes: [ 100000, 100000 ]
   dt: d
   data: [ 1 ]
