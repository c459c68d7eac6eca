// report.html: a page a person opens in a browser (offline, from file://) that gathers what a command wrote:
// the input, the depth colour maps with their colour bar, the error maps, the figures (the metrics table, the
// depth range, the camera, the sizes), and an interactive 3D view of the point clouds (three.js from Debian's
// libjs-three, copied next to the page: drag to rotate, wheel to zoom, right-drag to pan). `eval`, `infer`
// and `video` write it with --report (docs/evaluation.md, docs/video.md).
//
//   Report r;
//   r.title = "endodepth infer";
//   r.facts = {{"depth range", "41.2 .. 98.7 mm"}};
//   r.groups.push_back({"Depth", {{"left image", "left.png", ""}, {"depth", "depth_scale.png", ""}}});
//   r.clouds.push_back({"prediction", data::cloudFromDepth(depth, occ, left, cam)});
//   requireThreeJs();                 // before any work: a missing libjs-three stops the command first
//   writeReport(staged.path(), r);    // report.html, report_points.js, three.min.js, OrbitControls.js
//
// The pictures are linked by their paths relative to the report's folder (they are files the command wrote
// there). The point data goes into report_points.js, loaded by a <script> element (a page opened from file://
// may not fetch files): per cloud its positions (float32, mm, the left camera's frame: x right, y down, z
// forward) and colours (uint8 RGB), base64, at most ReportOptions::max_points points, evenly subsampled in
// pixel order.
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "data/visualize.h"

namespace endodepth::eval {

struct EvalResult;

// A PNG the command wrote, shown with a title above and an optional caption below.
struct ReportImage {
  std::string title;
  std::string path;  // relative to the report's folder, '/' between components ("frames/0000_a/left.png")
  std::string caption;
};
// Pictures under one heading (eval: one saved frame).
struct ReportGroup {
  std::string title;
  std::vector<ReportImage> images;
};
// A point cloud of the 3D view. The view starts at the camera (the origin), looking at the cloud's median
// depth, with the field of view and aspect that just hold the cloud's points (for the points of a whole
// image: the camera's own).
struct ReportCloud {
  std::string title;
  data::Cloud cloud;  // points in mm in the left camera's frame, colours RGB, median_depth
};

struct Report {
  std::string title;                                       // the page's title and heading
  std::string summary;                                     // a line below the heading (may be empty)
  std::vector<std::pair<std::string, std::string>> facts;  // a two-column table: name, value
  std::string table_title;                                 // heading of `table` ("Metrics")
  std::string table;  // preformatted text shown as it is (eval: the table the command prints)
  std::vector<ReportGroup> groups;
  std::vector<ReportCloud> clouds;  // none: no 3D view, no three.js copied
};

// The most points of one cloud the report keeps (a 1280x1024 frame has 1.3 M).
inline constexpr std::size_t kReportMaxPoints = 200000;

struct ReportOptions {
  std::size_t max_points = kReportMaxPoints;  // per cloud, at least 1
  std::filesystem::path three_dir;            // empty = threeJsDir()
};

// The folder three.js is copied from: $ENDODEPTH_THREE_JS when set, else the one found at build time
// (Debian's libjs-three: /usr/share/javascript/three). It holds three.min.js and
// examples/js/controls/OrbitControls.js.
std::filesystem::path threeJsDir();
// Throws endodepth::Error naming the missing file, libjs-three and ENDODEPTH_THREE_JS when `dir` (empty =
// threeJsDir()) lacks one of the two files.
void requireThreeJs(const std::filesystem::path& dir = {});

// Writes report.html into `dir` and, when the report has clouds, report_points.js, three.min.js and
// OrbitControls.js beside it, each atomically. Errors are endodepth::Error naming the file.
void writeReport(const std::filesystem::path& dir, const Report& report, const ReportOptions& options = {});

// The report of `endodepth eval`: the figures of the run, `table` (the text the command prints), and per
// saved frame its pictures and its predicted and GT point clouds (read back from the frame folder's PLYs).
// `dir` is the folder the outputs are in now (the frames' SavedFrame::dir are inside it).
Report evalReport(const EvalResult& result, const std::filesystem::path& dir, const std::string& table);

// The pieces of the page, public for the tests.
// Text for HTML content and attribute values: & < > " ' as character references.
std::string htmlEscape(std::string_view text);
// A relative path for an href/src attribute: each byte outside [A-Za-z0-9-._~/] percent-encoded.
std::string urlPath(std::string_view path);
// Standard base64 (RFC 4648, with '=' padding).
std::string base64(const void* data, std::size_t bytes);
// The indices of the points kept of n: all when n <= max, else floor(i * n / max) for i < max.
std::vector<std::size_t> subsampleIndices(std::size_t n, std::size_t max);

}  // namespace endodepth::eval
