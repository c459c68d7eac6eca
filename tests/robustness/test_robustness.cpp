// The bad-input battery: every subcommand given missing, truncated, corrupt, NaN, huge or contradictory input, as a
// user would. Each case names its command line, the exit status and a fragment the message must contain. Every case
// also checks that
//   - no input changed (hashes of the whole fixture before and after) and nothing was written among them;
//   - a failed run leaves no output behind (its --out path does not exist afterwards, no partial folder or
//     temporary file anywhere);
//   - the process exited (no signal) and printed no raw library message (libpng, OpenCV, std::terminate);
//   - an error starts with "endodepth: error:".
// Placeholders in a case: {F} the fixture (tests/robustness/fixture.h), {T} the case's own empty scratch folder,
// {O} = {T}/out, {K} the project's kernels folder.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "tests/robustness/fixture.h"
#include "tests/support/cli_run.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif
#ifndef ENDODEPTH_KERNELS_SRC
#define ENDODEPTH_KERNELS_SRC "kernels"
#endif

namespace endodepth::robustness {
namespace {

struct Case {
  const char* name;
  const char* args;         // after "endodepth"
  int status;               // expected exit status
  const char* message;      // a fragment the output must contain
  const char* env = "";     // "A=1 B=2" before the command
  const char* setup = "";   // a shell command run first (e.g. copying into {T})
  const char* expect = "";  // files under {O} a successful run must leave, comma-separated
};

// clang-format off
const Case kCases[] = {
    // --- the command line ------------------------------------------------------------------------------------
    {"NoCommand", "", 1, "A subcommand is required"},
    {"UnknownCommand", "frobnicate", 1, "unknown command 'frobnicate'"},
    {"UnknownFlagBeforeMissingRequired", "infer --bogus 1", 1, "unknown option or argument '--bogus'"},
    {"CountZero", "synth --out {O} --count 0", 1, "--count: must be greater than 0, got 0"},
    {"NegativeSeed", "synth --out {O} --seed -1 --count 1", 1, "--seed: must not be negative"},
    {"NotANumber", "infer --left {F}/left.png --right {F}/right.png --out {O} --scale abc", 1, "--scale"},
    {"HelpExitsZero", "infer --help", 0, "--left"},
    {"DevicesBadChoice", "devices --device 7:7", 1, "device '7:7' matches no OpenCL device"},
    {"DeviceEnvBogus", "devices", 1, "'bogus' is not a valid device choice", "ENDODEPTH_DEVICE=bogus"},
    {"KernelFolderMissing", "selftest --steps 1", 1, "is not a directory", "ENDODEPTH_KERNELS=/nonexistent/kernels"},
    {"DemoNegativeSteps", "demo --steps -3 --out {O}", 1, "--steps"},
    {"AblationUnknownFlag", "ablation --frobnicate", 1, "unknown option or argument '--frobnicate'"},
    {"SelftestZeroSteps", "selftest --steps 0", 1, "--steps: must be greater than 0"},

    // --- a kernel that does not build, with a cold compiler cache: a message, no crash -----------------------
    {"BrokenKernelInfer",
     "infer --weights {F}/w.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1,
     "failed on device", "ENDODEPTH_KERNELS={T}/k POCL_CACHE_DIR={T}/pocl",
     "cp -r {K} {T}/k && echo 'broken(' >> {T}/k/elementwise.cl"},
    {"BrokenKernelSelftest", "selftest --steps 5", 1, "failed on device",
     "ENDODEPTH_KERNELS={T}/k POCL_CACHE_DIR={T}/pocl", "cp -r {K} {T}/k && echo 'broken(' >> {T}/k/optim.cl"},

    // --- infer: images ---------------------------------------------------------------------------------------
    {"InferLeftMissing", "infer --left {F}/nope.png --right {F}/right.png --out {O}", 1, "file not found: {F}/nope.png"},
    {"InferLeftFolder", "infer --left {F}/folder.png --right {F}/right.png --out {O}", 1, "not a regular file"},
    {"InferLeftTruncated", "infer --left {F}/trunc.png --right {F}/right.png --out {O}", 1, "{F}/trunc.png"},
    {"InferLeftCorruptChunk", "infer --left {F}/crc.png --right {F}/right.png --out {O}", 1, "cannot decode {F}/crc.png"},
    {"InferLeftHugeHeader", "infer --left {F}/huge.png --right {F}/right.png --out {O}", 1, "larger than OpenCV's limit"},
    {"InferLeftNotAnImage", "infer --left {F}/text.png --right {F}/right.png --out {O}", 1, "cannot decode image {F}/text.png"},
    {"InferTooSmall", "infer --left {F}/small.png --right {F}/small.png --out {O}", 1, "128"},
    {"InferSizeMismatch", "infer --left {F}/left.png --right {F}/other_size.png --out {O}", 1, "must have the same size"},
    // --- infer: weights --------------------------------------------------------------------------------------
    {"InferWeightsMissing", "infer --weights {F}/nope.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "{F}/nope.safetensors"},
    {"InferWeightsFolder", "infer --weights {F}/folder.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "is a folder, not a safetensors file"},
    {"InferWeightsTruncated", "infer --weights {F}/trunc.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "outside the"},
    {"InferWeightsGarbage", "infer --weights {F}/garbage.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "not a safetensors file"},
    {"InferWeightsHugeHeader", "infer --weights {F}/hugehdr.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "header length"},
    {"InferWeightsBadJson", "infer --weights {F}/badjson.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "bad safetensors header"},
    {"InferWeightsHugeOffsets", "infer --weights {F}/offsets.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "data_offsets [0,1e+30]: must be two integers"},
    {"InferWeightsNegativeShape", "infer --weights {F}/negshape.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "dimensions must be integers >= 0"},
    {"InferWeightsNaN", "infer --weights {F}/nan.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "holds a non-finite value"},
    {"InferWeightsAreGradients", "infer --weights {F}/grad.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "a gradient file (written by `endodepth grad`)"},
    {"InferWeightsOtherModel", "infer --weights {F}/othermodel.safetensors --left {F}/left.png --right {F}/right.png --out {O}", 1, "do not fit the model"},
    {"InferNoShippedModel", "infer --left {F}/left.png --right {F}/right.png --out {O}", 1, "ENDODEPTH_MODELS", "ENDODEPTH_MODELS={T}/none"},
    // --- infer: calibration, flags, output -------------------------------------------------------------------
    {"InferCalibMissing", "infer --left {F}/left.png --right {F}/right.png --calib {F}/nope.json --out {O}", 1, "{F}/nope.json"},
    {"InferCalibHugeDoffs", "infer --left {F}/left.png --right {F}/right.png --calib {F}/calib_doffs.json --out {O}", 1, "doffs 1e+30 px is implausible"},
    {"InferCalibNegativeFocal", "infer --left {F}/left.png --right {F}/right.png --calib {F}/calib_fx.json --out {O}", 1, "focal"},
    {"InferCalibNotJson", "infer --left {F}/left.png --right {F}/right.png --calib {F}/calib_text.json --out {O}", 1, "{F}/calib_text.json"},
    {"InferCalibMissingKey", "infer --left {F}/left.png --right {F}/right.png --calib {F}/calib_nofx.json --out {O}", 1, "'fx'"},
    {"InferCalibOtherSize", "infer --left {F}/left.png --right {F}/right.png --calib {F}/calib_size.json --out {O}", 1, "is for 320x256 images"},
    {"InferScaleZero", "infer --left {F}/left.png --right {F}/right.png --out {O} --scale 0", 1, "--scale"},
    {"InferScaleTooSmall", "infer --left {F}/left.png --right {F}/right.png --out {O} --scale 0.1", 1, "below STTR-light's"},
    {"InferDespecularBogus", "infer --left {F}/left.png --right {F}/right.png --out {O} --despecular bogus", 1, "--despecular"},
    {"InferOutHoldsInputs", "infer --left {F}/left.png --right {F}/right.png --out {F}", 1, "holds --left"},
    {"InferOutIsAFile", "infer --left {F}/left.png --right {F}/right.png --out {F}/calib.json", 1, "exists and is not a folder"},
    {"InferOutIsTheLeftImage", "infer --left {F}/left.png --right {F}/right.png --out {F}/left.png", 1, "holds --left"},
    {"InferOutIsUsersFolder", "infer --left {F}/left.png --right {F}/right.png --out {F}/userdir", 1, "was not written by endodepth"},
    {"InferOutHoldsOtherCommand", "infer --left {F}/left.png --right {F}/right.png --out {F}/s", 1, "holds the output of `synth`"},
    {"InferBadDevice", "infer --left {F}/left.png --right {F}/right.png --out {O} --device 7:7", 1, "matches no OpenCL device"},
    {"InferWritesAll", "infer --weights {F}/w.safetensors --left {F}/left.png --right {F}/right.png --calib {F}/calib.json --out {O}", 0, "\"points\"", "", "",
     "disparity.pfm,occlusion.pfm,depth.exr,depth_scale.png,points.ply,infer.json"},
    {"InferReplacesItsOwnOutput", "infer --model sgbm --left {F}/left.png --right {F}/right.png --out {O}", 0, "disparity.pfm", "",
     "mkdir -p {O} && echo infer > {O}/.endodepth-output && echo old > {O}/stale.txt", "disparity.pfm,!stale.txt"},
    // --- infer --report: report.html with its assets, or nothing at all ---------------------------------------
    {"InferReportWritesAll", "infer --weights {F}/w.safetensors --left {F}/left.png --right {F}/right.png --calib {F}/calib.json --out {O} --report", 0, "report.html", "", "",
     "report.html,report_points.js,three.min.js,OrbitControls.js,left.png,depth_scale.png,points_view.png,points.ply,infer.json"},
    {"InferReportNeedsCalib", "infer --left {F}/left.png --right {F}/right.png --out {O} --report", 1, "--report needs --calib"},
    {"InferReportNoThreeJs", "infer --left {F}/left.png --right {F}/right.png --calib {F}/calib.json --out {O} --report", 1,
     "--report: three.js not found: {T}/none/three.min.js", "ENDODEPTH_THREE_JS={T}/none"},
    {"InferReportNaNWeights", "infer --weights {F}/nan.safetensors --left {F}/left.png --right {F}/right.png --calib {F}/calib.json --out {O} --report", 1, "holds a non-finite value"},

    // --- eval ------------------------------------------------------------------------------------------------
    {"EvalDataMissing", "eval --dataset synthetic --data {F}/nope --out {O}", 1, "--data {F}/nope: not a directory"},
    {"EvalUnknownKind", "eval --dataset bogus --data {F}/s --out {O}", 1, "unknown dataset kind"},
    {"EvalUnknownModel", "eval --dataset synthetic --data {F}/s --model bogus --out {O}", 1, "unknown model"},
    {"EvalSplitNotHamlyn", "eval --dataset synthetic --data {F}/s --split {F}/calib.json --model sgbm --out {O}", 1, "split files are for --dataset hamlyn"},
    {"EvalSplitMissing", "eval --dataset hamlyn --data {F}/s --split {T}/none.txt --model sgbm --out {O}", 1, "none.txt"},
    {"EvalMissingRightView", "eval --dataset synthetic --data {F}/ds_noright --model sgbm --out {O}", 1, "000001.png"},
    {"EvalTruncatedGt", "eval --dataset synthetic --data {F}/ds_truncgt --model sgbm --out {O}", 1, "000001.exr"},
    {"EvalSizeMismatch", "eval --dataset synthetic --data {F}/ds_size --model sgbm --out {O}", 1, "000001"},
    {"EvalNoValidGt", "eval --dataset synthetic --data {F}/ds_nangt --model sgbm --out {O}", 1, "ground truth"},
    {"EvalNaNWeights", "eval --dataset synthetic --data {F}/s --weights {F}/nan.safetensors --out {O}", 1, "non-finite value"},
    {"EvalOutIsData", "eval --dataset synthetic --data {F}/s --model sgbm --out {F}/s", 1, "holds --data"},
    {"EvalOutIsUsersFolder", "eval --dataset synthetic --data {F}/s --model sgbm --out {F}/userdir", 1, "was not written by endodepth"},
    {"EvalOutHoldsInfer", "eval --dataset synthetic --data {F}/s --model sgbm --out {O}", 1, "holds the output of `infer`", "",
     "mkdir -p {O} && echo infer > {O}/.endodepth-output"},
    {"EvalReplacesStaleResults", "eval --dataset synthetic --data {F}/s --model sgbm --out {O} --quiet", 0, "ALL", "",
     "mkdir -p {O}/frames/old && echo eval > {O}/.endodepth-output && echo old > {O}/metrics.json && echo old > {O}/frames/old/x",
     "metrics.json,table.txt,!frames/old"},
    {"EvalReportWritesAll", "eval --dataset synthetic --data {F}/s --model sgbm --save-frames 1 --out {O} --quiet --report", 0, "report.html", "", "",
     "report.html,report_points.js,three.min.js,OrbitControls.js,table.txt"},

    // --- rectify ---------------------------------------------------------------------------------------------
    {"RectifyOutHoldsRaw", "rectify --calib {T}/stereo.yaml --left {T}/l.png --right {T}/r.png --out {T}", 1, "holds --left", "",
     "cp {F}/stereo.yaml {T}/ && cp {F}/left.png {T}/l.png && cp {F}/right.png {T}/r.png"},
    {"RectifyHugeSize", "rectify --calib {F}/stereo.yaml --left {F}/left.png --right {F}/right.png --out {O} --size 100000x100000", 1, "--size 100000x100000: each side"},
    {"RectifyEmptyYaml", "rectify --calib {F}/empty.yaml --left {F}/left.png --right {F}/right.png --out {O}", 1, "{F}/empty.yaml: the calibration file is empty"},
    {"RectifyDistortionDataMismatch", "rectify --calib {F}/dcount.yaml --left {F}/left.png --right {F}/right.png --out {O}", 1, "'D1' is not a 2-D matrix of its values (1x5, 4 values)"},
    {"RectifyDistortionCount", "rectify --calib {F}/dthree.yaml --left {F}/left.png --right {F}/right.png --out {O}", 1, "'D1' must be a vector of 4, 5, 8, 12 or 14"},
    {"RectifyGarbageYaml", "rectify --calib {F}/garbage.yaml --left {F}/left.png --right {F}/right.png --out {O}", 1, "{F}/garbage.yaml: cannot parse calibration file"},
    {"RectifyCalibMissing", "rectify --calib {F}/nope.yaml --left {F}/left.png --right {F}/right.png --out {O}", 1, "{F}/nope.yaml"},
    {"RectifyRawMissing", "rectify --calib {F}/stereo.yaml --left {F}/nope.png --right {F}/right.png --out {O}", 1, "{F}/nope.png"},
    {"RectifyWritesAll", "rectify --calib {F}/stereo.yaml --left {F}/left.png --right {F}/right.png --out {O} --no-check", 0, "calib.json", "", "",
     "left.png,right.png,calib.json"},

    // --- despecular ------------------------------------------------------------------------------------------
    {"DespecularOutIsIn", "despecular --in {T}/a.png --out {T}/a.png", 1, "the output would overwrite the input", "", "cp {F}/left.png {T}/a.png"},
    {"DespecularMaskOutIsIn", "despecular --in {T}/a.png --out {O}.png --mask-out {T}/a.png", 1, "--mask-out", "", "cp {F}/left.png {T}/a.png"},
    {"DespecularOutIsInViaDotDot", "despecular --in {T}/a.png --out {T}/x/../a.png", 1, "same file", "", "mkdir -p {T}/x && cp {F}/left.png {T}/a.png"},
    {"DespecularInMissing", "despecular --in {F}/nope.png --out {O}.png", 1, "{F}/nope.png"},
    {"DespecularBadMethod", "despecular --in {F}/left.png --out {O}.png --method bogus", 1, "--method"},
    {"DespecularNetNaNWeights", "despecular --in {F}/left.png --out {O}.png --method net --weights {F}/nan.safetensors", 1, "{F}/nan.safetensors"},

    // --- loss ------------------------------------------------------------------------------------------------
    {"LossGradIsPred", "loss --pred {T}/p.exr --gt {F}/gt.exr --intrinsics 200,200,80,64 --grad {T}/p.exr", 1, "the output would overwrite the input", "", "cp {F}/pred.exr {T}/p.exr"},
    {"LossGtAllNaN", "loss --pred {F}/pred.exr --gt {F}/nan.pfm --intrinsics 200,200,80,64", 1, "no valid pixel"},
    {"LossPredTruncatedPfm", "loss --pred {F}/trunc.pfm --gt {F}/gt.exr --intrinsics 200,200,80,64", 1, "truncated PFM"},
    {"LossPredHugePfm", "loss --pred {F}/hugehdr.pfm --gt {F}/gt.exr --intrinsics 200,200,80,64", 1, "invalid PFM size"},
    {"LossPredNotPfm", "loss --pred {F}/notpfm.pfm --gt {F}/gt.exr --intrinsics 200,200,80,64", 1, "not a PFM file"},
    {"LossGtTruncatedExr", "loss --pred {F}/pred.exr --gt {F}/trunc.exr --intrinsics 200,200,80,64", 1, "{F}/trunc.exr"},
    {"LossSizeMismatch", "loss --pred {F}/small.pfm --gt {F}/gt.exr --intrinsics 200,200,80,64", 1, "size mismatch"},
    {"LossBadIntrinsics", "loss --pred {F}/pred.exr --gt {F}/gt.exr --intrinsics 200,200", 1, "--intrinsics"},

    // --- grad, init-weights ----------------------------------------------------------------------------------
    {"GradOutIsWeights", "grad --weights {T}/w.safetensors --left {F}/left.png --right {F}/right.png --disparity {F}/s/disparity/000000.pfm --out {T}/w.safetensors", 1, "the output would overwrite the input", "", "cp {F}/w.safetensors {T}/"},
    {"GradDisparityMissing", "grad --weights {F}/w.safetensors --left {F}/left.png --right {F}/right.png --disparity {F}/nope.pfm --out {O}.safetensors", 1, "{F}/nope.pfm"},
    {"InitWeightsOutIsFolder", "init-weights --out {F}/userdir", 1, "is a folder; give a file name"},
    {"ExportWeightsOutIsIn", "export-weights --in {T}/w.safetensors --out {T}/w.safetensors", 1, "the output would overwrite the input", "", "cp {F}/w.safetensors {T}/"},
    {"ExportWeightsInMissing", "export-weights --in {F}/nope.safetensors --out {O}.safetensors", 1, "{F}/nope.safetensors"},

    // --- synth, bench, training ------------------------------------------------------------------------------
    {"SynthHugeSize", "synth --out {O} --size 100000x100000 --count 1", 1, "--size 100000x100000: each side"},
    {"SynthBadSize", "synth --out {O} --size abc --count 1", 1, "--size must look like WxH"},
    {"SynthBadKind", "synth --out {O} --kind bogus", 1, "--kind"},
    {"SynthOutIsUsersFolder", "synth --out {F}/userdir --count 1 --size 64x64", 1, "was not written by endodepth"},
    {"BenchHugeSize", "bench --what infer --size 100000x100000", 1, "--size '100000x100000'"},
    {"BenchUnknownWhat", "bench --what bogus --size 128x128", 1, "--what"},
    {"TrainDataMissing", "train --dataset synthetic --data {F}/nope --out {O} --steps 1", 1, "{F}/nope"},
    {"TrainInitNaN", "train --dataset synthetic --data {F}/s --init {F}/nan.safetensors --out {O} --steps 1", 1, "non-finite value"},
    {"TrainInitGradients", "train --dataset synthetic --data {F}/s --init {F}/grad.safetensors --out {O} --steps 1", 1, "a gradient file (written by `endodepth grad`)"},
    {"AblationBadDevice", "ablation --data {F}/s --test {F}/s --out {O} --device 7:7", 1, "matches no OpenCL device"},
    {"DespecularTrainBadDevice", "despecular-train --data {F}/s --out {O} --steps 1 --device 7:7", 1, "matches no OpenCL device"},
    {"TrainBadDevice", "train --dataset synthetic --data {F}/s --out {O} --steps 1 --device 7:7", 1, "matches no OpenCL device"},
    {"DemoBadDevice", "demo --out {O} --device 7:7", 1, "matches no OpenCL device"},
    {"BenchBadDevice", "bench --what infer --size 128x128 --device 7:7", 1, "matches no OpenCL device"},
    {"BenchBadMemoryBudget", "bench --what infer --size 128x128 --memory-budget 3Q", 1, "--memory-budget '3Q': unknown unit"},

    // --- video ------------------------------------------------------------------------------------------------
    {"VideoNotAVideo", "video --left {F}/garbage.safetensors --out {O}", 1, "cannot be opened as a video"},
    {"VideoTooSmall", "video --left {F}/left.png --out {O}", 1, "the views are 160x64"},
    {"VideoMissing", "video --left {T}/none.mp4 --out {O}", 1, "none.mp4"},
    {"VideoBadLayout", "video --left {F}/left.png --layout diagonal --out {O}", 1, "--layout diagonal: unknown layout"},
    {"VideoFoldersNeedRight", "video --left {T} --layout folders --out {O}", 1, "needs --right"},
    {"VideoFoldersUnpaired", "video --left {T}/l --right {T}/r --layout folders --out {O}", 1, "must pair up",
     "", "mkdir -p {T}/l {T}/r && cp {F}/left.png {T}/l/a.png && cp {F}/left.png {T}/l/b.png && cp {F}/right.png {T}/r/a.png"},
    {"VideoFoldersEmpty", "video --left {T}/l --right {T}/r --layout folders --out {O}", 1, "no image files",
     "", "mkdir -p {T}/l {T}/r"},
    {"VideoOutHoldsInput", "video --left {T}/l --right {T}/r --layout folders --out {T}", 1, "holds --left",
     "", "mkdir -p {T}/l {T}/r && cp {F}/left.png {T}/l/a.png && cp {F}/right.png {T}/r/a.png"},
    {"VideoCalibWrongSize", "video --left {T}/l --right {T}/r --layout folders --calib {F}/calib_size.json --out {O}", 1,
     "is for 320x256 images", "", "mkdir -p {T}/l {T}/r && cp {F}/left.png {T}/l/a.png && cp {F}/right.png {T}/r/a.png"},
    {"VideoRawCalibRectifies", "video --left {T}/l --right {T}/r --layout folders --calib {F}/stereo.yaml --out {O}", 0, "\"calibration\":\"raw\"",
     "", "mkdir -p {T}/l {T}/r && cp {F}/left.png {T}/l/a.png && cp {F}/right.png {T}/r/a.png", "depth.mp4,summary.json"},
    {"RenderNotAPly", "render --ply {F}/calib.json --calib {F}/calib.json --out {O}.png", 1, "not a PLY file"},
    {"RenderOutIsThePly", "render --ply {T}/p.ply --calib {F}/calib.json --out {T}/p.ply", 1, "would overwrite the input", "", "cp {F}/calib.json {T}/p.ply"},
    {"VideoCloudNeedsCalib", "video --left {F}/left.png --cloud-video --out {O}", 1, "--cloud-video needs --calib"},
    {"VideoBadDepthRange", "video --left {F}/left.png --depth-range 0:0 --out {O}", 1, "--depth-range '0:0'"},
    {"VideoFoldersWrite", "video --left {T}/l --right {T}/r --layout folders --calib {F}/calib.json --out {O}", 0, "\"frames\":1",
     "", "mkdir -p {T}/l {T}/r && cp {F}/left.png {T}/l/a.png && cp {F}/right.png {T}/r/a.png", "depth.mp4,preview.png,summary.json"},
    {"VideoReportWritesAll", "video --left {T}/l --right {T}/r --layout folders --calib {F}/calib.json --out {O} --report", 0, "report.html",
     "", "mkdir -p {T}/l {T}/r && cp {F}/left.png {T}/l/a.png && cp {F}/right.png {T}/r/a.png",
     "report.html,preview_left.png,preview.png,report_points.js,three.min.js,OrbitControls.js"},
    {"VideoReportWithoutCalib", "video --left {T}/l --right {T}/r --layout folders --out {O} --report", 0, "report.html",
     "", "mkdir -p {T}/l {T}/r && cp {F}/left.png {T}/l/a.png && cp {F}/right.png {T}/r/a.png",
     "report.html,preview_left.png,preview.png,!report_points.js,!three.min.js"},
    {"EvalWrongLayout", "eval --dataset scared --data {F}/s --out {O}", 1, "holds no sample"},
    {"InferSpecularWeightsAreSttr", "infer --left {F}/left.png --right {F}/right.png --out {O} --despecular net --despecular-weights {F}/w.safetensors", 1, "not a specularity network"},
    {"TrainResumeNoValidCheckpoint", "train --resume {T}/run --dataset synthetic --data {F}/s --steps 2", 1, "none of its 2 checkpoints is usable", "",
     "mkdir {T}/run && cp {F}/garbage.safetensors {T}/run/ckpt_00000002.safetensors && cp {F}/trunc.safetensors {T}/run/ckpt_00000001.safetensors"},
    {"TrainResumeBadFile", "train --resume {F}/w.safetensors --dataset synthetic --data {F}/s --out {O} --steps 2", 1, "cannot resume from this file"},
    {"TrainResumeGradients", "train --resume {F}/grad.safetensors --dataset synthetic --data {F}/s --out {O} --steps 2", 1, "a gradient file"},
    {"SelftestOneStepIsHonest", "selftest --steps 1", 0, "selftest OK (the loss fell"},
    {"DespecularTrainDataMissing", "despecular-train --data {F}/nope --out {O} --steps 1", 1, "{F}/nope"},
};
// clang-format on

std::string replaceAll(std::string s, const std::string& from, const std::string& to) {
  for (std::size_t pos = 0; (pos = s.find(from, pos)) != std::string::npos; pos += to.size())
    s.replace(pos, from.size(), to);
  return s;
}

// Partial folders and temporary files (data/fs.h) anywhere under `dir`.
std::vector<std::string> leftovers(const fs::path& dir) {
  std::vector<std::string> out;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return out;
  for (auto it = fs::recursive_directory_iterator(dir); it != fs::recursive_directory_iterator(); ++it) {
    const std::string name = it->path().filename().string();
    if (it.depth() == 0 && (name == "pocl" || name == "k")) {  // a case's own compiler cache and kernels
      it.disable_recursion_pending();
      continue;
    }
    if (name.find(".partial-") != std::string::npos || name.find(".tmp-") != std::string::npos ||
        name.find(".tmp.") != std::string::npos || name.find(".old-") != std::string::npos)
      out.push_back(it->path().string());
  }
  return out;
}

// The case's name in test listings (instead of gtest's bytes of the struct).
void PrintTo(const Case& c, std::ostream* os) {
  *os << c.name;
}

class Battery : public ::testing::TestWithParam<Case> {};

TEST_P(Battery, Case) {
  const Case& c = GetParam();
  const fs::path& F = fixtureDir();
  std::random_device rd;
  const fs::path T =
      fs::temp_directory_path() / ("endodepth_battery_" + std::string(c.name) + "_" + std::to_string(rd()));
  fs::create_directories(T);
  auto expand = [&](const std::string& s) {
    return replaceAll(replaceAll(replaceAll(replaceAll(s, "{F}", F.string()), "{O}", (T / "out").string()),
                                 "{T}", T.string()),
                      "{K}", ENDODEPTH_KERNELS_SRC);
  };
  if (*c.setup != '\0') {
    ASSERT_EQ(std::system(expand(c.setup).c_str()), 0) << expand(c.setup);
  }
  std::error_code ec;
  const bool out_existed = fs::exists(T / "out", ec);
  const auto out_before = hashTree(T / "out");
  const auto before = hashTree(F);

  const std::string args = expand(c.args), message = expand(c.message);
  const auto r =
      endodepth::testing::runCli(std::string("timeout -s KILL 300 ") + ENDODEPTH_BINARY, args, expand(c.env));
  const std::string where = "endodepth " + args + "\n--- output ---\n" + r.out;

  EXPECT_EQ(r.status, c.status) << where;
  EXPECT_NE(r.out.find(message), std::string::npos) << "expected '" << message << "' in\n" << where;
  for (const char* raw : {"\nlibpng", "OpenCV(", "terminate called", "Success\n", "179769313486"}) {
    EXPECT_EQ(("\n" + r.out).find(raw), std::string::npos) << "raw library text '" << raw << "' in\n"
                                                           << where;
  }
  if (c.status != 0) {
    EXPECT_NE(r.out.find("endodepth: error:"), std::string::npos) << where;
    // Nothing half-written: the output is as it was (absent, or the setup's).
    EXPECT_EQ(fs::exists(T / "out", ec), out_existed) << where;
    EXPECT_EQ(hashTree(T / "out"), out_before) << "the failed run changed its --out folder\n" << where;
    std::error_code e2;
    EXPECT_FALSE(fs::exists(fs::path(T / "out").string() + ".png", e2)) << where;
  } else {
    std::string list = c.expect;
    for (std::size_t start = 0; !list.empty() && start <= list.size();) {
      const std::size_t comma = list.find(',', start);
      std::string item = list.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
      const bool absent = !item.empty() && item[0] == '!';
      if (absent) item = item.substr(1);
      EXPECT_EQ(fs::exists(T / "out" / item, ec), !absent) << item << "\n" << where;
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
  }
  const auto after = hashTree(F);
  for (const auto& [k, v] : before) {
    auto it = after.find(k);
    EXPECT_TRUE(it != after.end() && it->second == v) << "input " << k << " changed or vanished\n" << where;
  }
  for (const auto& [k, v] : after)
    EXPECT_TRUE(before.count(k)) << "written among the inputs: " << k << "\n" << where;
  EXPECT_TRUE(leftovers(T).empty() && leftovers(F).empty())
      << "partial output left: " << (leftovers(T).empty() ? leftovers(F)[0] : leftovers(T)[0]) << "\n"
      << where;
  fs::remove_all(T, ec);
}

INSTANTIATE_TEST_SUITE_P(Robustness, Battery, ::testing::ValuesIn(kCases),
                         [](const ::testing::TestParamInfo<Case>& p) { return std::string(p.param.name); });

TEST(Robustness, CoversEveryCommandWithAtLeastSixtyCases) {
  EXPECT_GE(std::size(kCases), 60u);
  for (const char* cmd : {"devices", "selftest", "demo", "ablation", "synth", "rectify", "loss", "infer",
                          "grad", "init-weights", "export-weights", "despecular", "despecular-train", "train",
                          "eval", "bench", "video", "render"}) {
    bool found = false;
    for (const Case& c : kCases) found = found || std::string(c.args).rfind(std::string(cmd) + " ", 0) == 0;
    EXPECT_TRUE(found) << "no case for `" << cmd << "`";
  }
}

}  // namespace
}  // namespace endodepth::robustness
