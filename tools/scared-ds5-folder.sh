# Sourced by tools/evaluate-endo-model.sh and tools/ablation-real-pairs.sh (not run on its own).
#
# ds5Folder BIN D5 OUT: SCARED dataset_5 keyframe_1 (the fixture folder D5) rectified with its official calibration
# into OUT/rectified (the log in OUT/rectify.txt: rectify warns that the rows do not line up, the calibration of
# datasets 4/5 being known to be wrong) and laid out as a one-frame folder dataset in OUT/folder.
ds5Folder() {
  local bin=$1 d5=$2 out=$3
  rm -rf "$out/rectified" "$out/folder"
  mkdir -p "$out"
  "$bin" rectify --calib "$d5/endoscope_calibration.yaml" --left "$d5/left_51.png" --right "$d5/right_51.png" \
    --depth-png "$d5/left_depthmap_51.png" --depth-scale 256 --out "$out/rectified" > "$out/rectify.txt" 2>&1
  local f=$out/folder
  mkdir -p "$f/left" "$f/right" "$f/depth"
  cp "$out/rectified/left.png" "$f/left/kf1.png"
  cp "$out/rectified/right.png" "$f/right/kf1.png"
  cp "$out/rectified/depth.exr" "$f/depth/kf1.exr"
  cp "$out/rectified/calib.json" "$f/calib.json"
}
