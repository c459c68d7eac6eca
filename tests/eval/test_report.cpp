// report.html (eval/report.h): the page's structure, escaping, the point data decoding to the points given
// (subsampled as stated), three.js copied beside it; and the page opened by headless Chromium from file://:
// it loads without an error (the page's own error marker in the DOM, and no console message at all) and its
// canvas shows the cloud (pixels other than the background in a screenshot). The Chromium tests are skipped
// when no chromium binary exists (tools/install-deps.sh installs it); see docs/testing.md.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <string>
#include <vector>

#include "data/fs.h"
#include "data/image_io.h"
#include "data/visualize.h"
#include "eval/report.h"
#include "runtime/error.h"
#include "tests/support/cli_run.h"
#include "tests/support/fixtures.h"

#ifndef ENDODEPTH_BINARY
#define ENDODEPTH_BINARY "endodepth"
#endif

namespace endodepth::eval {
namespace {

namespace fs = std::filesystem;

class TempDir {
 public:
  explicit TempDir(const std::string& tag)
      : path_(fs::temp_directory_path() / ("endodepth_report_" + tag + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

std::vector<unsigned char> unbase64(const std::string& s) {
  std::vector<unsigned char> out;
  std::uint32_t acc = 0;
  int bits = 0;
  for (const char c : s) {
    int v = -1;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    if (c >= '0' && c <= '9') v = c - '0' + 52;
    if (c == '+') v = 62;
    if (c == '/') v = 63;
    if (c == '=') break;
    if (v < 0) ADD_FAILURE() << "not a base64 digit: " << c;
    acc = (acc << 6) | static_cast<std::uint32_t>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out.push_back(static_cast<unsigned char>((acc >> bits) & 0xffu));
    }
  }
  return out;
}

// The clouds of report_points.js ("window.endodepthClouds = [...];").
nlohmann::json readClouds(const fs::path& file) {
  const std::string js = testing::readFileBytes(file);
  const std::string head = "window.endodepthClouds = ";
  const std::size_t at = js.find(head);
  EXPECT_NE(at, std::string::npos) << js.substr(0, 200);
  const std::size_t end = js.rfind("];");
  return nlohmann::json::parse(js.substr(at + head.size(), end + 1 - at - head.size()));
}

data::Cloud rampCloud(std::size_t n) {
  data::Cloud c;
  for (std::size_t i = 0; i < n; ++i) {
    const float f = static_cast<float>(i);
    c.points.emplace_back(f * 0.5f - 3.0f, -f * 0.25f, 50.0f + f);
    c.colours.emplace_back(static_cast<unsigned char>(i % 256), static_cast<unsigned char>((i * 7) % 256),
                           static_cast<unsigned char>(255 - i % 256));
  }
  c.median_depth = 50.0f + static_cast<float>(n / 2);
  return c;
}

TEST(ReportPieces, EscapingEncodingAndSubsampling) {
  EXPECT_EQ(htmlEscape("a<b>&\"c\"'d'"), "a&lt;b&gt;&amp;&quot;c&quot;&#39;d&#39;");
  EXPECT_EQ(htmlEscape("plain text"), "plain text");
  EXPECT_EQ(urlPath("frames/0001_a b/left.png"), "frames/0001_a%20b/left.png");
  EXPECT_EQ(urlPath("x\"<#?.png"), "x%22%3C%23%3F.png");
  EXPECT_EQ(base64("", 0), "");
  EXPECT_EQ(base64("f", 1), "Zg==");
  EXPECT_EQ(base64("fo", 2), "Zm8=");
  EXPECT_EQ(base64("foo", 3), "Zm9v");
  EXPECT_EQ(base64("foobar", 6), "Zm9vYmFy");
  const unsigned char high[] = {0xff, 0xfe, 0x00, 0x80};
  EXPECT_EQ(base64(high, 4), "//4AgA==");
  EXPECT_EQ(subsampleIndices(3, 5), (std::vector<std::size_t>{0, 1, 2}));
  EXPECT_EQ(subsampleIndices(10, 4), (std::vector<std::size_t>{0, 2, 5, 7}));
  const std::vector<std::size_t> big = subsampleIndices(1310720, 200000);
  ASSERT_EQ(big.size(), 200000u);
  EXPECT_EQ(big.back(), std::size_t{1310720} * 199999 / 200000);
}

TEST(Report, StructureEscapingPointsAndThreeJs) {
  TempDir t("structure");
  Report r;
  r.title = "endodepth <test> & 'report'";
  r.summary = "summary <script>alert(1)</script>";
  r.facts = {{"depth range", "40.0 .. 90.5 mm"}, {"name <b>", "value \"quoted\" & more"}};
  r.table_title = "Metrics";
  r.table = "model | MAE\n<x> | 1.0\n";
  r.groups.push_back({"Frame a&b",
                      {{"left <image>", "frames/0001_a b/left.png", "caption </figcaption>"},
                       {"depth", "depth_scale.png", ""}}});
  r.clouds.push_back({"small \"cloud\" </script>", rampCloud(10)});
  r.clouds.push_back({"big", rampCloud(1000)});
  ReportOptions o;
  o.max_points = 300;
  writeReport(t.path(), r, o);

  for (const char* f : {"report.html", "report_points.js", "three.min.js", "OrbitControls.js"})
    EXPECT_TRUE(fs::is_regular_file(t.path() / f)) << f;
  const fs::path three = threeJsDir();
  EXPECT_EQ(testing::readFileBytes(t.path() / "three.min.js"),
            testing::readFileBytes(three / "three.min.js"));
  EXPECT_EQ(testing::readFileBytes(t.path() / "OrbitControls.js"),
            testing::readFileBytes(three / "examples/js/controls/OrbitControls.js"));
  for (const auto& e : fs::directory_iterator(t.path()))
    EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << "no temporary file left";

  const std::string html = testing::readFileBytes(t.path() / "report.html");
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(html.find("<meta charset=\"utf-8\">"), std::string::npos);
  EXPECT_NE(html.find("<title>endodepth &lt;test&gt; &amp; &#39;report&#39;</title>"), std::string::npos);
  EXPECT_NE(html.find("summary &lt;script&gt;alert(1)&lt;/script&gt;"), std::string::npos);
  EXPECT_EQ(html.find("<script>alert"), std::string::npos);
  EXPECT_NE(html.find("<th>name &lt;b&gt;</th><td>value &quot;quoted&quot; &amp; more</td>"),
            std::string::npos);
  EXPECT_NE(html.find("<pre>model | MAE\n&lt;x&gt; | 1.0\n</pre>"), std::string::npos);
  EXPECT_NE(html.find("<h2>Frame a&amp;b</h2>"), std::string::npos);
  EXPECT_NE(html.find("src=\"frames/0001_a%20b/left.png\" alt=\"left &lt;image&gt;\""), std::string::npos);
  EXPECT_NE(html.find("<figcaption>caption &lt;/figcaption&gt;</figcaption>"), std::string::npos);
  EXPECT_NE(html.find("src=\"depth_scale.png\""), std::string::npos);
  EXPECT_NE(html.find("<button type=\"button\">small &quot;cloud&quot; &lt;/script&gt;</button>"),
            std::string::npos);
  EXPECT_NE(html.find("at most 300 points"), std::string::npos) << "the page states the maximum";
  const std::size_t three_at = html.find("<script src=\"three.min.js\"></script>");
  const std::size_t orbit_at = html.find("<script src=\"OrbitControls.js\"></script>");
  const std::size_t points_at = html.find("<script src=\"report_points.js\"></script>");
  ASSERT_NE(three_at, std::string::npos);
  ASSERT_NE(orbit_at, std::string::npos);
  ASSERT_NE(points_at, std::string::npos);
  EXPECT_LT(three_at, orbit_at);
  EXPECT_LT(orbit_at, points_at);
  EXPECT_NE(html.find("id=\"report-status\" data-state=\"loading\""), std::string::npos);
  EXPECT_EQ(html.find("http://"), std::string::npos) << "nothing from the network";
  EXPECT_EQ(html.find("https://"), std::string::npos) << "nothing from the network";

  const nlohmann::json clouds = readClouds(t.path() / "report_points.js");
  ASSERT_EQ(clouds.size(), 2u);
  EXPECT_EQ(clouds[0]["title"], "small \"cloud\" </script>");
  for (std::size_t k = 0; k < 2; ++k) {
    const data::Cloud& c = r.clouds[k].cloud;
    const std::size_t n = c.points.size(), kept = std::min<std::size_t>(n, 300);
    EXPECT_EQ(clouds[k]["count"], kept);
    EXPECT_EQ(clouds[k]["total"], n);
    EXPECT_FLOAT_EQ(clouds[k]["median_mm"].get<float>(), c.median_depth);
    const std::vector<unsigned char> pos = unbase64(clouds[k]["positions"]);
    const std::vector<unsigned char> col = unbase64(clouds[k]["colours"]);
    ASSERT_EQ(pos.size(), kept * 12);
    ASSERT_EQ(col.size(), kept * 3);
    for (std::size_t i = 0; i < kept; ++i) {
      const std::size_t src = kept == n ? i : i * n / kept;  // evenly spread, in order
      for (int a = 0; a < 3; ++a) {
        std::uint32_t u = 0;
        for (int b = 0; b < 4; ++b) u |= std::uint32_t{pos[i * 12 + a * 4 + b]} << (8 * b);  // little-endian
        float v = 0;
        std::memcpy(&v, &u, sizeof v);
        ASSERT_EQ(v, c.points[src][a]) << "cloud " << k << " point " << i << " axis " << a;
        ASSERT_EQ(col[i * 3 + a], c.colours[src][a]) << "cloud " << k << " point " << i;
      }
    }
  }
}

TEST(Report, WithoutCloudsNoViewerAndNoThreeJs) {
  TempDir t("noclouds");
  Report r;
  r.title = "video";
  r.groups.push_back({"Preview", {{"first frame", "preview.png", ""}}});
  writeReport(t.path(), r);
  const std::string html = testing::readFileBytes(t.path() / "report.html");
  EXPECT_EQ(html.find("<script src="), std::string::npos);
  EXPECT_EQ(html.find("id=\"viewer\""), std::string::npos);
  EXPECT_FALSE(fs::exists(t.path() / "three.min.js"));
  EXPECT_FALSE(fs::exists(t.path() / "report_points.js"));
}

TEST(Report, MissingThreeJsIsAClearErrorAndWritesNothing) {
  TempDir t("nothree");
  Report r;
  r.title = "x";
  r.clouds.push_back({"c", rampCloud(5)});
  ReportOptions o;
  o.three_dir = t.path() / "none";
  try {
    writeReport(t.path() / "out", r, o);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("--report: three.js not found: " + (o.three_dir / "three.min.js").string()),
              std::string::npos)
        << m;
    EXPECT_NE(m.find("libjs-three"), std::string::npos) << m;
    EXPECT_NE(m.find("ENDODEPTH_THREE_JS"), std::string::npos) << m;
  }
  EXPECT_FALSE(fs::exists(t.path() / "out"));
  EXPECT_THROW(requireThreeJs(o.three_dir), Error);
  EXPECT_NO_THROW(requireThreeJs());
}

// --- headless Chromium -------------------------------------------------------------------------------------

// $ENDODEPTH_CHROMIUM, else the first of chromium, chromium-browser, google-chrome on the PATH; "" when none.
std::string findChromium() {
  if (const char* env = std::getenv("ENDODEPTH_CHROMIUM"); env != nullptr && *env != '\0') return env;
  for (const char* name : {"chromium", "chromium-browser", "google-chrome"}) {
    const testing::CliResult r = testing::runCli("command", std::string("-v ") + name);
    if (r.status == 0 && !r.out.empty()) return r.out.substr(0, r.out.find('\n'));
  }
  return "";
}

struct PageRun {
  int status = -1;
  std::string dom, log;
  cv::Mat shot;  // BGR
};

// Opens `page` headless (root needs --no-sandbox; WebGL on the CPU through SwiftShader), dumps the DOM after
// the load event, takes a screenshot of the window, with console messages logged to stderr. Never longer than
// the timeout.
PageRun openPage(const std::string& chromium, const fs::path& page, const fs::path& scratch) {
  const fs::path shot = scratch / "shot.png";
  const std::string cmd =
      "timeout -k 5 90 " + chromium +
      " --headless --no-sandbox --use-angle=swiftshader --enable-unsafe-swiftshader --no-first-run"
      " --user-data-dir=" +
      (scratch / "profile").string() +
      " --enable-logging=stderr --v=0 --window-size=1280,2000 --screenshot=" + shot.string() +
      " --dump-dom file://" + page.string();
  PageRun r;
  const testing::CliResult c = testing::runCli("", cmd, "", /*split_stderr=*/true);
  r.status = c.status;
  r.dom = c.out;
  r.log = c.err;
  if (fs::exists(shot)) r.shot = cv::imread(shot.string(), cv::IMREAD_COLOR);
  return r;
}

// An attribute of <p id="report-status" ...> in a dumped DOM ("" when it has none).
std::string statusAttribute(const std::string& dom, const std::string& name) {
  std::smatch m;
  if (!std::regex_search(dom, m, std::regex("<p id=\"report-status\"[^>]*>"))) return "<no status element>";
  const std::string tag = m.str();
  std::smatch a;
  if (!std::regex_search(tag, a, std::regex(name + "=\"([^\"]*)\""))) return "";
  return a[1].str();
}

std::string consoleLines(const std::string& log) {
  std::string lines;
  std::size_t at = 0;
  while ((at = log.find(":CONSOLE", at)) != std::string::npos) {
    const std::size_t start = log.rfind('\n', at), end = log.find('\n', at);
    lines += log.substr(start == std::string::npos ? 0 : start + 1,
                        end - (start == std::string::npos ? 0 : start + 1)) +
             "\n";
    at = end == std::string::npos ? log.size() : end;
  }
  return lines;
}

// The page loaded without an error (its marker, no console message) and its canvas, where the page says it is
// and inside the window, shows the cloud: at least 10 % of its pixels differ from the background colour
// (40, 40, 40).
void expectLoadedAndDrawn(const PageRun& run) {
  ASSERT_EQ(run.status, 0) << "chromium failed or timed out\n" << run.log;
  EXPECT_EQ(statusAttribute(run.dom, "data-state"), "ok") << run.dom.substr(0, 3000);
  EXPECT_EQ(consoleLines(run.log), "") << "the page logs nothing when all is well";
  const std::string rect = statusAttribute(run.dom, "data-canvas");
  int x = 0, y = 0, w = 0, h = 0;
  ASSERT_EQ(std::sscanf(rect.c_str(), "%d,%d,%d,%d", &x, &y, &w, &h), 4) << "data-canvas '" << rect << "'";
  ASSERT_FALSE(run.shot.empty()) << "no screenshot\n" << run.log;
  ASSERT_GT(w, 100);
  ASSERT_GT(h, 100);
  ASSERT_GE(x, 0);
  ASSERT_GE(y, 0);
  ASSERT_LE(x + w, run.shot.cols);
  ASSERT_LE(y + h, run.shot.rows);
  const cv::Mat canvas = run.shot(cv::Rect(x, y, w, h));
  int drawn = 0;
  for (int yy = 0; yy < canvas.rows; ++yy) {
    for (int xx = 0; xx < canvas.cols; ++xx) {
      const cv::Vec3b p = canvas.at<cv::Vec3b>(yy, xx);
      if (std::abs(p[0] - 40) + std::abs(p[1] - 40) + std::abs(p[2] - 40) > 30) ++drawn;
    }
  }
  std::printf("canvas %dx%d at %d,%d: %.1f %% of its pixels drawn\n", w, h, x, y, 100.0 * drawn / (w * h));
  EXPECT_GE(drawn, w * h / 10) << "canvas " << w << "x" << h << " at " << x << "," << y;
  EXPECT_LT(drawn, w * h) << "the background shows too";
}

// A curved surface seen by a 160 x 120 camera, coloured by a smooth pattern.
data::Cloud surfaceCloud(const data::Camera& cam) {
  cv::Mat depth(cam.height, cam.width, CV_32FC1), rgb(cam.height, cam.width, CV_8UC3);
  for (int y = 0; y < cam.height; ++y) {
    for (int x = 0; x < cam.width; ++x) {
      const double u = (x - cam.cx) / cam.width, v = (y - cam.cy) / cam.height;
      depth.at<float>(y, x) = static_cast<float>(60.0 + 25.0 * (u * u + v * v));
      rgb.at<cv::Vec3b>(y, x) =
          cv::Vec3b(static_cast<unsigned char>(60 + x), static_cast<unsigned char>(80 + y),
                    static_cast<unsigned char>(200 - x / 2));
    }
  }
  return data::cloudFromDepth(depth, {}, rgb, cam);
}

TEST(ReportChromium, LoadsWithoutErrorsAndDrawsTheCloud) {
  const std::string chromium = findChromium();
  if (chromium.empty())
    GTEST_SKIP() << "no chromium binary (chromium, chromium-browser, google-chrome) on the PATH";
  TempDir t("chromium");
  data::Camera cam;
  cam.fx = cam.fy = 150.0;
  cam.cx = 79.5;
  cam.cy = 59.5;
  cam.width = 160;
  cam.height = 120;
  cam.baseline_mm = 5.0;
  cv::Mat left(cam.height, cam.width, CV_8UC3, cv::Scalar(200, 120, 60));
  fs::create_directories(t.path() / "out");
  data::writeImage8(t.path() / "out" / "left.png", left);
  Report r;
  r.title = "endodepth <chromium test>";
  r.facts = {{"camera", "fx 150 px"}};
  r.groups.push_back({"Input", {{"left image", "left.png", ""}}});
  r.clouds.push_back({"surface", surfaceCloud(cam)});
  writeReport(t.path() / "out", r);

  // 19200 points seen from the side: about 44 % of the canvas drawn (eval's page below: about 28 %).
  expectLoadedAndDrawn(openPage(chromium, t.path() / "out" / "report.html", t.path()));
}

// The report of the command itself (every picture it links exists, two clouds): `eval --report` with SGBM on
// a one-pair synthetic dataset.
TEST(ReportChromium, EvalReportLoadsWithoutErrorsAndDrawsTheCloud) {
  const std::string chromium = findChromium();
  if (chromium.empty())
    GTEST_SKIP() << "no chromium binary (chromium, chromium-browser, google-chrome) on the PATH";
  TempDir t("chromium_eval");
  const std::string bin = ENDODEPTH_BINARY, d = t.path().string();
  const testing::CliResult s = testing::runCli(
      bin, "synth --out " + d + "/s --size 160x128 --count 1 --seed 5 --quiet --kind laparoscopy");
  ASSERT_EQ(s.status, 0) << s.out;
  const testing::CliResult e =
      testing::runCli(bin, "eval --dataset synthetic --data " + d +
                               "/s --model sgbm --save-frames 1 --quiet --report --out " + d + "/out");
  ASSERT_EQ(e.status, 0) << e.out;
  EXPECT_NE(e.out.find("report.html"), std::string::npos) << e.out;
  const std::string html = testing::readFileBytes(t.path() / "out" / "report.html");
  EXPECT_NE(html.find("<pre>"), std::string::npos) << "the metrics table";
  EXPECT_NE(html.find("error_color.png"), std::string::npos) << "the error map";
  EXPECT_EQ(readClouds(t.path() / "out" / "report_points.js").size(), 2u) << "prediction and GT";
  expectLoadedAndDrawn(openPage(chromium, t.path() / "out" / "report.html", t.path()));
}

// The marker is not vacuous: a page with a picture that is not there says so.
TEST(ReportChromium, AMissingPictureMarksThePage) {
  const std::string chromium = findChromium();
  if (chromium.empty())
    GTEST_SKIP() << "no chromium binary (chromium, chromium-browser, google-chrome) on the PATH";
  TempDir t("chromium_missing");
  fs::create_directories(t.path() / "out");
  Report r;
  r.title = "missing";
  r.groups.push_back({"Input", {{"left image", "nothere.png", ""}}});
  writeReport(t.path() / "out", r);
  const PageRun run = openPage(chromium, t.path() / "out" / "report.html", t.path());
  ASSERT_EQ(run.status, 0) << run.log;
  EXPECT_EQ(statusAttribute(run.dom, "data-state"), "error") << run.dom.substr(0, 3000);
  EXPECT_NE(run.dom.find("cannot load file://"), std::string::npos) << run.dom.substr(0, 3000);
}

}  // namespace
}  // namespace endodepth::eval
