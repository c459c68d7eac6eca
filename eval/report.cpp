#include "eval/report.h"

#include <fmt/core.h>

#include <algorithm>
#include <bit>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <nlohmann/json.hpp>
#include <string>

#include "data/fs.h"
#include "eval/evaluation.h"
#include "runtime/error.h"

#ifndef ENDODEPTH_THREE_JS_DIR
#define ENDODEPTH_THREE_JS_DIR "/usr/share/javascript/three"
#endif

namespace endodepth::eval {
namespace {

namespace fs = std::filesystem;

constexpr const char* kThreeJs = "three.min.js";
constexpr const char* kOrbitControls = "OrbitControls.js";
constexpr const char* kOrbitControlsSource = "examples/js/controls/OrbitControls.js";

// A JSON string literal of `text` (invalid UTF-8 replaced), for report_points.js.
std::string jsonString(const std::string& text) {
  return nlohmann::json(text).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

// The little-endian bytes of the kept points' positions (3 float32 each) or colours (3 uint8 each).
std::string positionBytes(const data::Cloud& c, const std::vector<std::size_t>& kept) {
  std::string bytes(kept.size() * 3 * sizeof(float), '\0');
  char* out = bytes.data();
  for (const std::size_t i : kept) {
    for (int k = 0; k < 3; ++k) {
      std::uint32_t u = std::bit_cast<std::uint32_t>(c.points[i][k]);
      if constexpr (std::endian::native == std::endian::big)
        u = (u >> 24) | ((u >> 8) & 0xff00u) | ((u << 8) & 0xff0000u) | (u << 24);
      std::memcpy(out, &u, sizeof u);
      out += sizeof u;
    }
  }
  return bytes;
}
std::string colourBytes(const data::Cloud& c, const std::vector<std::size_t>& kept) {
  std::string bytes(kept.size() * 3, '\0');
  std::size_t o = 0;
  for (const std::size_t i : kept)
    for (int k = 0; k < 3; ++k) bytes[o++] = static_cast<char>(c.colours[i][k]);
  return bytes;
}

// The first view of a cloud: a camera at the origin whose vertical field of view and aspect just hold the
// kept points (their largest |x| / z and |y| / z), which for a cloud of a whole image is the camera's own.
struct Frustum {
  double fov_deg = 50.0, aspect = 4.0 / 3.0;
};
Frustum frustumOf(const data::Cloud& c, const std::vector<std::size_t>& kept) {
  double tx = 0, ty = 0;
  for (const std::size_t i : kept) {
    const cv::Vec3f& p = c.points[i];
    if (!(p[2] > 0.0f) || !std::isfinite(p[0]) || !std::isfinite(p[1])) continue;
    tx = std::max(tx, std::abs(static_cast<double>(p[0]) / p[2]));
    ty = std::max(ty, std::abs(static_cast<double>(p[1]) / p[2]));
  }
  Frustum f;
  if (tx > 1e-6 && ty > 1e-6 && tx < 100 && ty < 100) {
    f.fov_deg = 2.0 * std::atan(ty) * 180.0 / 3.14159265358979323846;
    f.aspect = std::clamp(tx / ty, 0.2, 5.0);
  }
  return f;
}

std::string pointsScript(const Report& r, const ReportOptions& o) {
  std::string js =
      "// The point clouds of report.html (endodepth): positions float32 little-endian (mm, the left "
      "camera's frame:\n// x right, y down, z forward) and colours uint8 RGB, "
      "base64.\nwindow.endodepthClouds = [\n";
  for (std::size_t k = 0; k < r.clouds.size(); ++k) {
    const ReportCloud& rc = r.clouds[k];
    const data::Cloud& c = rc.cloud;
    if (c.colours.size() != c.points.size())
      throw Error(fmt::format("report: cloud '{}' has {} points but {} colours", rc.title, c.points.size(),
                              c.colours.size()));
    const std::vector<std::size_t> kept = subsampleIndices(c.points.size(), o.max_points);
    const Frustum f = frustumOf(c, kept);
    const std::string pos = positionBytes(c, kept), col = colourBytes(c, kept);
    js += fmt::format(
        "{{\"title\": {}, \"count\": {}, \"total\": {}, \"median_mm\": {}, \"fov_deg\": {:.4f}, "
        "\"aspect\": {:.4f},\n \"positions\": \"{}\",\n \"colours\": \"{}\"}}{}\n",
        jsonString(rc.title), kept.size(), c.points.size(),
        std::isfinite(c.median_depth) && c.median_depth > 0 ? c.median_depth : 1.0f, f.fov_deg, f.aspect,
        base64(pos.data(), pos.size()), base64(col.data(), col.size()), k + 1 < r.clouds.size() ? "," : "");
  }
  js += "];\n";
  return js;
}

// Collects what goes wrong on the page (script errors, pictures or scripts that do not load, console errors
// and warnings) into #report-status, so that a reader sees it and a test finds it (data-state="error").
constexpr const char* kErrorCapture = R"JS(
(function () {
  var errors = [];
  function show() {
    var s = document.getElementById('report-status');
    if (s && errors.length) {
      s.setAttribute('data-state', 'error');
      s.textContent = 'Error: ' + errors.join(' | ');
    }
  }
  window.reportErrors = errors;
  window.reportError = function (msg) { errors.push(String(msg)); show(); };
  window.addEventListener('error', function (e) {
    var t = e.target;
    if (t && t !== window && (t.src || t.href)) window.reportError('cannot load ' + (t.src || t.href));
    else window.reportError(e.message + (e.filename ? ' (' + e.filename + ':' + e.lineno + ')' : ''));
  }, true);
  window.addEventListener('unhandledrejection', function (e) {
    window.reportError('unhandled: ' + e.reason);
  });
  ['error', 'warn'].forEach(function (k) {
    var original = console[k];
    console[k] = function () {
      window.reportError(Array.prototype.join.call(arguments, ' '));
      return original.apply(console, arguments);
    };
  });
  document.addEventListener('DOMContentLoaded', show);
})();
)JS";

// Marks the page loaded (data-state="ok" unless an error came first) and, with a 3D view, records where its
// canvas is (data-canvas="x,y,width,height" in CSS pixels of the page).
constexpr const char* kReady = R"JS(
function reportReady(text, canvas) {
  var s = document.getElementById('report-status');
  if (canvas) {
    var b = canvas.getBoundingClientRect();
    s.setAttribute('data-canvas', [b.left + window.scrollX, b.top + window.scrollY, b.width, b.height]
        .map(Math.round).join(','));
  }
  if (window.reportErrors.length) return;
  s.setAttribute('data-state', 'ok');
  s.textContent = text;
}
)JS";

// The 3D view: one WebGL canvas, a button per cloud (the view is kept when switching, so that a prediction
// and its ground truth are compared from the same side), the point size, the camera's own view and a turned
// one.
constexpr const char* kViewer = R"JS(
(function () {
  var clouds = window.endodepthClouds || [];
  var box = document.getElementById('viewer');
  var info = document.getElementById('viewer-info');
  function decode(b64) {
    var s = atob(b64), a = new Uint8Array(s.length);
    for (var i = 0; i < s.length; ++i) a[i] = s.charCodeAt(i);
    return a;
  }
  var renderer;
  try {
    renderer = new THREE.WebGLRenderer({antialias: false});
  } catch (e) {
    window.reportError('the 3D view needs WebGL, which this browser does not offer (' + e.message + ')');
    return;
  }
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setClearColor(0x282828);
  box.appendChild(renderer.domElement);
  var scene = new THREE.Scene();
  // The clouds are in the camera's frame (y down, z forward); three.js looks down -z with y up.
  var frame = new THREE.Group();
  frame.scale.set(1, -1, -1);
  scene.add(frame);
  var camera = new THREE.PerspectiveCamera(50, 4 / 3, 0.1, 1000);
  var controls = new THREE.OrbitControls(camera, renderer.domElement);
  // Points scale with distance, so that the surface stays closed when zooming in: at the median depth a point
  // covers about 1.5 x the area one point of the cloud's grid takes (the cloud of an image of about
  // sqrt(count / aspect) rows of points), times the chosen factor.
  var material = new THREE.PointsMaterial({size: 1, sizeAttenuation: true, vertexColors: THREE.VertexColors});
  var factor = 1;
  function pointSize() {
    var c = clouds[current], rows = Math.max(1, Math.sqrt(c.count / c.aspect));
    material.size = factor * 1.5 * 2 * c.median_mm / rows;
  }
  var objects = [], current = -1;
  function build(k) {
    if (!objects[k]) {
      var c = clouds[k], g = new THREE.BufferGeometry();
      g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(decode(c.positions).buffer), 3));
      g.setAttribute('color', new THREE.BufferAttribute(decode(c.colours), 3, true));
      objects[k] = new THREE.Points(g, material);
    }
    return objects[k];
  }
  function render() { renderer.render(scene, camera); }
  function resize() {
    var c = clouds[current];
    var w = Math.max(240, Math.min(box.clientWidth || 640, 1200));
    var h = Math.round(Math.min(Math.max(w / c.aspect, 180), 900));
    renderer.setSize(w, h);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
  // The camera's own view (turned = false), or turned by 30 degrees about the vertical and 15 about the
  // horizontal axis through the point at the median depth, from 1.5 x that depth, so that the relief shows.
  function view(turned) {
    var c = clouds[current], m = c.median_mm;
    camera.fov = c.fov_deg;
    camera.near = m / 100;
    camera.far = m * 100;
    camera.up.set(0, 1, 0);
    controls.target.set(0, 0, -m);
    if (turned) {
      var yaw = 30 * Math.PI / 180, pitch = 15 * Math.PI / 180, d = 1.5 * m;
      camera.position.set(d * Math.sin(yaw) * Math.cos(pitch), d * Math.sin(pitch),
                          -m + d * Math.cos(yaw) * Math.cos(pitch));
    } else {
      camera.position.set(0, 0, 0);
    }
    resize();
    controls.update();
    render();
  }
  var buttons = document.querySelectorAll('#viewer-clouds button');
  function show(k, keepView) {
    if (current >= 0) frame.remove(objects[current]);
    current = k;
    frame.add(build(k));
    for (var i = 0; i < buttons.length; ++i) buttons[i].className = i === k ? 'on' : '';
    var c = clouds[k];
    info.textContent = c.title + ': ' + c.count + ' points' +
        (c.count < c.total ? ' shown of ' + c.total + ' (evenly subsampled)' : '');
    pointSize();
    if (keepView) render(); else view(true);
  }
  for (var i = 0; i < buttons.length; ++i)
    buttons[i].addEventListener('click', (function (k) { return function () { show(k, true); }; })(i));
  document.getElementById('viewer-turned').addEventListener('click', function () { view(true); });
  document.getElementById('viewer-camera').addEventListener('click', function () { view(false); });
  document.getElementById('viewer-size').addEventListener('change', function (e) {
    factor = Number(e.target.value);
    pointSize();
    render();
  });
  controls.addEventListener('change', render);
  window.addEventListener('resize', function () { resize(); render(); });
  show(0, false);
  reportReady('Loaded; the 3D view shows ' + clouds[0].title + '.', renderer.domElement);
})();
)JS";

constexpr const char* kStyle = R"CSS(
body { font-family: sans-serif; margin: 1.5em; color: #222; background: #fafafa; max-width: 1400px; }
h1 { margin: 0 0 0.2em 0; font-size: 1.6em; }
h2 { font-size: 1.2em; margin: 1.4em 0 0.5em 0; border-bottom: 1px solid #ccc; }
#report-status { font-size: 0.9em; color: #555; }
#report-status[data-state="error"] { color: #b00; font-weight: bold; }
table.facts { border-collapse: collapse; }
table.facts th, table.facts td { text-align: left; padding: 0.15em 1em 0.15em 0; vertical-align: top; }
table.facts th { font-weight: normal; color: #555; }
pre { background: #fff; border: 1px solid #ddd; padding: 0.6em; overflow-x: auto; }
.images { display: flex; flex-wrap: wrap; gap: 1em; }
figure { margin: 0; max-width: 100%; }
figure img { height: 20em; width: auto; max-width: 100%; object-fit: contain; border: 1px solid #ccc;
             display: block; }
figcaption { font-size: 0.85em; color: #555; max-width: 40em; }
figure .title { font-weight: bold; font-size: 0.9em; margin-bottom: 0.2em; }
#viewer { width: 100%; max-width: 1200px; }
#viewer canvas { display: block; cursor: grab; }
#viewer-controls { margin: 0.4em 0; }
#viewer-controls button { margin: 0 0.3em 0.3em 0; }
#viewer-controls button.on { font-weight: bold; }
.hint { font-size: 0.85em; color: #555; }
)CSS";

void copyAsset(const fs::path& from, const fs::path& to) {
  data::writeFileAtomic(to, data::readFile(from, "three.js (libjs-three)"));
}

}  // namespace

fs::path threeJsDir() {
  const char* env = std::getenv("ENDODEPTH_THREE_JS");
  if (env != nullptr && *env != '\0') return env;
  return ENDODEPTH_THREE_JS_DIR;
}

void requireThreeJs(const fs::path& dir) {
  const fs::path d = dir.empty() ? threeJsDir() : dir;
  for (const fs::path& f : {d / kThreeJs, d / kOrbitControlsSource}) {
    std::error_code ec;
    if (!fs::is_regular_file(f, ec)) {
      throw Error(fmt::format(
          "--report: three.js not found: {} (install Debian's libjs-three, or set ENDODEPTH_THREE_JS to a "
          "folder with {} and {})",
          f.string(), kThreeJs, kOrbitControlsSource));
    }
  }
}

std::string htmlEscape(std::string_view text) {
  std::string s;
  s.reserve(text.size());
  for (const char c : text) {
    switch (c) {
      case '&':
        s += "&amp;";
        break;
      case '<':
        s += "&lt;";
        break;
      case '>':
        s += "&gt;";
        break;
      case '"':
        s += "&quot;";
        break;
      case '\'':
        s += "&#39;";
        break;
      default:
        s += c;
    }
  }
  return s;
}

std::string urlPath(std::string_view path) {
  std::string s;
  for (const char ch : path) {
    const auto c = static_cast<unsigned char>(ch);
    if (std::isalnum(c) || c == '-' || c == '.' || c == '_' || c == '~' || c == '/') {
      s += ch;
    } else {
      s += fmt::format("%{:02X}", c);
    }
  }
  return s;
}

std::string base64(const void* data, std::size_t bytes) {
  static constexpr char kDigits[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  const auto* p = static_cast<const unsigned char*>(data);
  std::string s;
  s.reserve((bytes + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 3 <= bytes; i += 3) {
    const std::uint32_t v = (std::uint32_t{p[i]} << 16) | (std::uint32_t{p[i + 1]} << 8) | p[i + 2];
    for (int k = 18; k >= 0; k -= 6) s += kDigits[(v >> k) & 63u];
  }
  if (i < bytes) {
    const std::uint32_t v = (std::uint32_t{p[i]} << 16) | (i + 1 < bytes ? std::uint32_t{p[i + 1]} << 8 : 0u);
    s += kDigits[(v >> 18) & 63u];
    s += kDigits[(v >> 12) & 63u];
    s += i + 1 < bytes ? kDigits[(v >> 6) & 63u] : '=';
    s += '=';
  }
  return s;
}

std::vector<std::size_t> subsampleIndices(std::size_t n, std::size_t max) {
  std::vector<std::size_t> idx;
  if (n <= max) {
    idx.resize(n);
    for (std::size_t i = 0; i < n; ++i) idx[i] = i;
    return idx;
  }
  idx.resize(max);
  const std::size_t q = n / max, rem = n % max;  // floor(i n / max) = i q + floor(i rem / max)
  for (std::size_t i = 0; i < max; ++i) idx[i] = i * q + i * rem / max;
  return idx;
}

void writeReport(const fs::path& dir, const Report& r, const ReportOptions& o) {
  if (o.max_points < 1) throw Error("report: the maximum number of points per cloud must be at least 1");
  const bool view3d = !r.clouds.empty();
  const fs::path three = o.three_dir.empty() ? threeJsDir() : o.three_dir;
  if (view3d) requireThreeJs(three);

  std::string h;
  h += "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n";
  h += "<meta name=\"generator\" content=\"endodepth\">\n";
  h += "<title>" + htmlEscape(r.title) + "</title>\n<style>" + kStyle + "</style>\n";
  h += std::string("<script>") + kErrorCapture + kReady + "</script>\n</head>\n<body>\n";
  h += "<h1>" + htmlEscape(r.title) + "</h1>\n";
  if (!r.summary.empty()) h += "<p class=\"summary\">" + htmlEscape(r.summary) + "</p>\n";
  h += "<p id=\"report-status\" data-state=\"loading\">Loading...</p>\n";
  if (!r.facts.empty()) {
    h += "<section id=\"facts\">\n<h2>Run</h2>\n<table class=\"facts\">\n";
    for (const auto& [name, value] : r.facts)
      h += "<tr><th>" + htmlEscape(name) + "</th><td>" + htmlEscape(value) + "</td></tr>\n";
    h += "</table>\n</section>\n";
  }
  if (!r.table.empty()) {
    h += "<section id=\"table\">\n<h2>" + htmlEscape(r.table_title.empty() ? "Table" : r.table_title) +
         "</h2>\n<pre>" + htmlEscape(r.table) + "</pre>\n</section>\n";
  }
  if (view3d) {
    h += "<section id=\"view3d\">\n<h2>3D view</h2>\n<div id=\"viewer-controls\"><span id=\"viewer-clouds\">";
    for (const ReportCloud& c : r.clouds) h += "<button type=\"button\">" + htmlEscape(c.title) + "</button>";
    h += "</span>\n<button type=\"button\" id=\"viewer-turned\">Turned view</button>"
         "<button type=\"button\" id=\"viewer-camera\">Camera view</button>\n<label>Point size <select "
         "id=\"viewer-size\">";
    for (const char* f : {"0.5", "1", "2", "4"})
      h += fmt::format("<option value=\"{}\"{}>x {}</option>", f,
                       std::string_view(f) == "1" ? " selected" : "", f);
    h += "</select></label></div>\n<div id=\"viewer\"></div>\n<p id=\"viewer-info\" class=\"hint\"></p>\n";
    h += fmt::format(
        "<p class=\"hint\">Drag to rotate about the scene, wheel to zoom, right-drag (or shift-drag) to pan. "
        "\"Camera view\" shows the scene as the camera saw it, \"Turned view\" from the side; switching "
        "clouds keeps the view. Each cloud keeps at most {} points (evenly subsampled); colours are the "
        "left image's; units mm.</p>\n</section>\n",
        o.max_points);
  }
  for (const ReportGroup& g : r.groups) {
    h += "<section class=\"group\">\n<h2>" + htmlEscape(g.title) + "</h2>\n<div class=\"images\">\n";
    for (const ReportImage& im : g.images) {
      const std::string src = htmlEscape(urlPath(im.path));
      h += "<figure><div class=\"title\">" + htmlEscape(im.title) + "</div><a href=\"" + src +
           "\"><img src=\"" + src + "\" alt=\"" + htmlEscape(im.title) + "\"></a>";
      if (!im.caption.empty()) h += "<figcaption>" + htmlEscape(im.caption) + "</figcaption>";
      h += "</figure>\n";
    }
    h += "</div>\n</section>\n";
  }
  if (view3d) {
    h +=
        fmt::format("<script src=\"{}\"></script>\n<script src=\"{}\"></script>\n", kThreeJs, kOrbitControls);
    h += "<script src=\"report_points.js\"></script>\n";
    h += std::string("<script>") + kViewer + "</script>\n";
  } else {
    h += "<script>reportReady('Loaded.', null);</script>\n";
  }
  h += "</body>\n</html>\n";

  if (view3d) {
    copyAsset(three / kThreeJs, dir / kThreeJs);
    copyAsset(three / kOrbitControlsSource, dir / kOrbitControls);
    data::writeFileAtomic(dir / "report_points.js", pointsScript(r, o));
  }
  data::writeFileAtomic(dir / "report.html", h);
}

Report evalReport(const EvalResult& r, const fs::path& dir, const std::string& table) {
  Report rep;
  rep.title = fmt::format("endodepth eval: {} on {}", r.model, r.dataset_root);
  rep.summary = fmt::format("{} of the dataset's {} frames evaluated ({}, kind {}).", r.frames.size(),
                            r.dataset_frames, r.dataset_root, r.dataset_kind);
  rep.facts = {
      {"model", r.model},
      {"dataset", fmt::format("{} ({})", r.dataset_root, r.dataset_kind)},
      {"frames", fmt::format("{} evaluated of {}", r.frames.size(), r.dataset_frames)},
      {"max depth", r.max_depth > 0 ? fmt::format("{} mm", r.max_depth) : std::string("none")},
      {"max disparity", r.max_disp > 0 ? fmt::format("{} px", r.max_disp) : std::string("none")},
      {"despecular", r.despecular},
      {"ALL depth MAE / RMSE", fmt::format("{:.3f} / {:.3f} mm", r.all.depth.mae(), r.all.depth.rmse())},
      {"ALL EPE / 3-px error",
       fmt::format("{:.3f} px / {:.2f} %", r.all.disp.epe(), 100.0 * r.all.disp.badRate())},
      {"occlusion IoU",
       r.all.disp.has_occlusion ? fmt::format("{:.4f}", r.all.disp.iou()) : std::string("n/a")},
      {"GT pixels without a prediction", fmt::format("{} of {} ({:.2f} %)", r.all.no_prediction,
                                                     r.all.gt_pixels, 100.0 * r.all.noPredictionShare())},
      {"time", fmt::format("{:.1f} s", r.seconds)},
  };
  rep.table_title = "Metrics (as table.txt)";
  rep.table = table;
  for (const SavedFrame& f : r.saved) {
    const fs::path rel = f.dir.lexically_relative(dir);
    if (rel.empty() || *rel.begin() == "..")
      throw Error(fmt::format("report: the frame folder {} is not inside {}", f.dir.string(), dir.string()));
    const std::string p = rel.generic_string() + "/";
    ReportGroup g;
    g.title = "Frame " + f.name;
    g.images = {
        {"left image", p + "left.png", ""},
        {"predicted depth", p + "depth_scale.png", "turbo, near = red, over the GT's 2nd..98th percentile"},
        {"GT depth", p + "gt_depth_scale.png", "the same colour scale"},
        {"|error|", p + "error_color.png",
         fmt::format(
             "|pred - GT| over [0, {:.2f} mm], dark blue = 0, dark red = the top; black = not evaluated",
             f.error_scale_mm)},
        {"predicted points", p + "points_view.png", "points.ply from a turned viewpoint"},
        {"GT points", p + "gt_points_view.png", "gt_points.ply from a turned viewpoint"},
    };
    rep.groups.push_back(std::move(g));
    rep.clouds.push_back({f.name + ": prediction", data::readPly(f.dir / "points.ply")});
    rep.clouds.push_back({f.name + ": GT", data::readPly(f.dir / "gt_points.ply")});
  }
  return rep;
}

}  // namespace endodepth::eval
