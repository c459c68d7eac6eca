%YAML:1.0
---
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1, 0, 0, 0, 1, 0, 0, 0, 1 ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -4.0, 0.0, 0.0 ]
M1: !!opencv-matrix
   rows:b3
   cols: 3
   dt: d
   data: [ 1000, 0, 640, 0, 1000, 512, 0, 0, 1 ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0, 0, 0, 0, 0 ]
M2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1000, 0, 640, 0, 1000, 512, 0, 0, 1 ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   deta: [ 0, 0, 0, 0, 0 ]
image_size: [ 1024, 1280 ]
