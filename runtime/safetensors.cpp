#include "runtime/safetensors.h"

#include <fmt/format.h>
#include <unistd.h>

#include <cstdint>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>

#include "runtime/error.h"

namespace fs = std::filesystem;

namespace endodepth {
namespace {

std::size_t dtypeSize(const std::string& dt) {
  if (dt == "F64" || dt == "I64" || dt == "U64") return 8;
  if (dt == "F32" || dt == "I32" || dt == "U32") return 4;
  if (dt == "F16" || dt == "BF16" || dt == "I16" || dt == "U16") return 2;
  if (dt == "U8" || dt == "I8" || dt == "BOOL") return 1;
  return 0;
}

template <typename Out>
std::vector<Out> convert(const HostTensor& t) {
  const std::size_t n = static_cast<std::size_t>(t.numel());
  std::vector<Out> out(n);
  auto load = [&](auto tag) {
    using T = decltype(tag);
    if (t.data.size() < n * sizeof(T)) throw Error("safetensors: tensor data shorter than its shape");
    for (std::size_t i = 0; i < n; ++i) {
      T v;
      std::memcpy(&v, t.data.data() + i * sizeof(T), sizeof(T));
      out[i] = static_cast<Out>(v);
    }
  };
  if (t.dtype == "F32")
    load(float{});
  else if (t.dtype == "F64")
    load(double{});
  else if (t.dtype == "I32")
    load(std::int32_t{});
  else if (t.dtype == "I64")
    load(std::int64_t{});
  else if (t.dtype == "U8" || t.dtype == "BOOL")
    load(std::uint8_t{});
  else
    throw Error(fmt::format("safetensors: cannot convert dtype {} to a floating-point array", t.dtype));
  return out;
}

}  // namespace

std::vector<float> HostTensor::toFloat() const {
  return convert<float>(*this);
}
std::vector<double> HostTensor::toDouble() const {
  return convert<double>(*this);
}

HostTensor HostTensor::fromFloat(const std::vector<float>& v, const Shape& shape) {
  if (static_cast<std::int64_t>(v.size()) != shapeNumel(shape)) {
    throw Error(fmt::format("HostTensor::fromFloat: {} values for shape {}", v.size(), shapeString(shape)));
  }
  HostTensor t;
  t.dtype = "F32";
  t.shape = shape;
  t.data.resize(v.size() * sizeof(float));
  if (!v.empty()) std::memcpy(t.data.data(), v.data(), t.data.size());
  return t;
}

std::uint64_t fnv1a64(const void* data, std::size_t n, std::uint64_t h) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 0x100000001b3ull;
  }
  return h;
}

std::string safetensorsChecksum(const SafetensorsFile& file) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  auto text = [&](const std::string& s) { h = fnv1a64(s.data(), s.size() + 1, h); };  // with its '\0'
  for (const auto& [k, v] : file.metadata) {
    if (k == kChecksumKey) continue;
    text("m");
    text(k);
    text(v);
  }
  for (const auto& [name, t] : file.tensors) {
    text("t");
    text(name);
    text(t.dtype);
    std::string shape;
    for (const auto d : t.shape) shape += std::to_string(d) + ",";
    text(shape);
    const std::uint64_t bytes = t.data.size();
    h = fnv1a64(&bytes, 8, h);
    h = fnv1a64(t.data.data(), t.data.size(), h);
  }
  return fmt::format("fnv1a64:{:016x}", h);
}

const HostTensor& SafetensorsFile::at(const std::string& name) const {
  auto it = tensors.find(name);
  if (it == tensors.end()) {
    throw Error(fmt::format("{}: no tensor named '{}'", path.empty() ? "safetensors" : path, name));
  }
  return it->second;
}

SafetensorsFile readSafetensors(const fs::path& path) {
  const std::string p = path.string();
  std::error_code fec;
  if (fs::is_directory(path, fec)) throw Error(fmt::format("{}: is a folder, not a safetensors file", p));
  if (!fs::exists(path, fec)) throw Error(fmt::format("{}: file not found", p));
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(fmt::format("{}: cannot open safetensors file", p));
  in.seekg(0, std::ios::end);
  const auto file_size = static_cast<std::uint64_t>(in.tellg());
  in.seekg(0);
  std::uint64_t header_len = 0;
  if (file_size < 8 || !in.read(reinterpret_cast<char*>(&header_len), 8)) {
    throw Error(fmt::format("{}: not a safetensors file (shorter than 8 bytes)", p));
  }
  if (header_len > file_size - 8 || header_len > (100u << 20)) {
    throw Error(fmt::format("{}: not a safetensors file (header length {} exceeds the file)", p, header_len));
  }
  std::string header(header_len, '\0');
  in.read(header.data(), static_cast<std::streamsize>(header_len));
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(header);
  } catch (const std::exception& e) {
    throw Error(fmt::format("{}: bad safetensors header: {}", p, e.what()));
  }
  if (!j.is_object()) throw Error(fmt::format("{}: bad safetensors header: not a JSON object", p));
  const std::uint64_t data_start = 8 + header_len;
  const std::uint64_t data_size = file_size - data_start;
  std::vector<std::uint8_t> blob(data_size);
  if (data_size > 0 &&
      !in.read(reinterpret_cast<char*>(blob.data()), static_cast<std::streamsize>(data_size))) {
    throw Error(fmt::format("{}: truncated safetensors data", p));
  }
  SafetensorsFile out;
  out.path = p;
  for (auto& [name, v] : j.items()) {
    if (name == "__metadata__") {
      for (auto& [k, mv] : v.items()) out.metadata[k] = mv.is_string() ? mv.get<std::string>() : mv.dump();
      continue;
    }
    try {
      HostTensor t;
      t.dtype = v.at("dtype").get<std::string>();
      // Sizes and offsets must be JSON integers >= 0: nlohmann would convert 1e30 or -1 to an unsigned
      // integer without complaint (undefined for a double out of range).
      const auto& shape = v.at("shape");
      if (!shape.is_array()) throw Error("shape is not a list");
      std::uint64_t numel = 1;
      for (const auto& d : shape) {
        if (!d.is_number_unsigned())
          throw Error(fmt::format("shape {}: dimensions must be integers >= 0", shape.dump()));
        const auto n = d.get<std::uint64_t>();
        if (n > (std::uint64_t{1} << 40) || (n > 0 && numel > (std::uint64_t{1} << 40) / n))
          throw Error(fmt::format("shape {} is too large", shape.dump()));
        numel *= n;
        t.shape.push_back(static_cast<std::int64_t>(n));
      }
      const auto& offs = v.at("data_offsets");
      if (!offs.is_array() || offs.size() != 2 || !offs[0].is_number_unsigned() ||
          !offs[1].is_number_unsigned())
        throw Error(fmt::format("data_offsets {}: must be two integers >= 0", offs.dump()));
      const auto b = offs[0].get<std::uint64_t>(), e = offs[1].get<std::uint64_t>();
      const std::size_t es = dtypeSize(t.dtype);
      if (es == 0) throw Error(fmt::format("unknown dtype {}", t.dtype));
      if (e < b || e > data_size)
        throw Error(fmt::format("data offsets [{}, {}) outside the {} bytes of data", b, e, data_size));
      if (e - b != numel * es) {
        throw Error(fmt::format("{} bytes for shape {} of {}", e - b, shapeString(t.shape), t.dtype));
      }
      t.data.assign(blob.begin() + static_cast<std::ptrdiff_t>(b),
                    blob.begin() + static_cast<std::ptrdiff_t>(e));
      out.tensors.emplace(name, std::move(t));
    } catch (const std::exception& ex) {
      throw Error(fmt::format("{}: tensor '{}': {}", p, name, ex.what()));
    }
  }
  if (const auto it = out.metadata.find(kChecksumKey); it != out.metadata.end()) {
    const std::string found = safetensorsChecksum(out);
    if (it->second != found) {
      throw Error(
          fmt::format("{}: corrupt file: checksum mismatch (expected {}, found {})", p, it->second, found));
    }
  }
  return out;
}

void writeSafetensors(const fs::path& path, const SafetensorsFile& file) {
  nlohmann::json j = nlohmann::json::object();
  std::map<std::string, std::string> metadata = file.metadata;
  metadata[kChecksumKey] = safetensorsChecksum(file);
  j["__metadata__"] = metadata;
  std::uint64_t offset = 0;
  for (const auto& [name, t] :
       file.tensors) {  // std::map: sorted names, as the reference implementation writes
    const std::size_t expect = static_cast<std::size_t>(t.numel()) * dtypeSize(t.dtype);
    if (dtypeSize(t.dtype) == 0 || expect != t.data.size()) {
      throw Error(fmt::format("{}: tensor '{}' has {} bytes for shape {} of {}", path.string(), name,
                              t.data.size(), shapeString(t.shape), t.dtype));
    }
    j[name] = {{"dtype", t.dtype}, {"shape", t.shape}, {"data_offsets", {offset, offset + t.data.size()}}};
    offset += t.data.size();
  }
  std::error_code dec;
  if (fs::is_directory(path, dec))
    throw Error(fmt::format("{}: is a folder; give a file name for the safetensors file", path.string()));
  std::string header = j.dump();
  while ((8 + header.size()) % 8 != 0) header.push_back(' ');  // align the data to 8 bytes
  const fs::path tmp = fs::path(path.string() + fmt::format(".tmp.{}", ::getpid()));
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw Error(fmt::format("{}: cannot open for writing", tmp.string()));
    const std::uint64_t len = header.size();
    out.write(reinterpret_cast<const char*>(&len), 8);
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    for (const auto& [name, t] : file.tensors) {
      out.write(reinterpret_cast<const char*>(t.data.data()), static_cast<std::streamsize>(t.data.size()));
    }
    out.flush();
    if (!out) {
      std::error_code ec;
      fs::remove(tmp, ec);
      throw Error(fmt::format("{}: write failed (disk full?)", tmp.string()));
    }
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    const std::string why = ec.message();
    fs::remove(tmp, ec);
    throw Error(fmt::format("{}: cannot rename the temporary file into place: {}", path.string(), why));
  }
}

HostTensor toHostTensor(const Tensor& t) {
  return HostTensor::fromFloat(t.toHost(), t.shape());
}

}  // namespace endodepth
