// Comparison helpers for tests: element-wise closeness with a report of the worst element.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "runtime/tensor.h"

namespace endodepth::testing {

// Passes when |actual_i - expected_i| <= atol + rtol * |expected_i| for every i (and sizes match, and no
// NaN/Inf appears where the expected value is finite). On failure the message gives the number of violations,
// the worst element (index, actual, expected, its error), the largest absolute and relative errors, and
// `what`.
::testing::AssertionResult allClose(const std::vector<float>& actual, const std::vector<double>& expected,
                                    double rtol, double atol, const std::string& what = "");
::testing::AssertionResult allClose(const std::vector<float>& actual, const std::vector<float>& expected,
                                    double rtol, double atol, const std::string& what = "");
::testing::AssertionResult allClose(const Tensor& actual, const std::vector<float>& expected, double rtol,
                                    double atol, const std::string& what = "");

// Bitwise equality of two float arrays (for determinism tests); reports the first differing element.
::testing::AssertionResult bitwiseEqual(const std::vector<float>& a, const std::vector<float>& b,
                                        const std::string& what = "");

// max_i |a_i - e_i| / max(max_i |e_i|, tiny): a scale-aware relative error of a whole array.
double maxRelativeError(const std::vector<float>& actual, const std::vector<double>& expected);

std::vector<double> toDouble(const std::vector<float>& v);

}  // namespace endodepth::testing
