// RowRing: the last few rows of an image that is made one row at a time.
//
// A filter that reads rows y - r .. y + r of an intermediate image needs only
// those 2r + 1 rows, not the whole image: row y lives in slot y % rows, so
// the rows in reach stay in cache. Rows are `width` samples, contiguous.
// RowSpan reads such rows (or a whole image: rows = 0) with the image's
// borders replicated, as the detector's filters define them.
#pragma once

#include <algorithm>
#include <cstddef>
#include <vector>

namespace pt::fw {

// Read access to the rows of an image of `height` rows, clamped to the image.
template <typename T>
struct RowSpan {
  const T* data = nullptr;
  int width = 0;
  int height = 0;
  int rows = 0;  // slots of a ring; 0: every row of the image is stored

  // Row j, j clamped to [0, height - 1] (replicated borders).
  const T* row(int j) const {
    const int c = std::clamp(j, 0, height - 1);
    return data + static_cast<std::size_t>(rows ? c % rows : c) * width;
  }
};

template <typename T>
class RowRing {
 public:
  // Keeps `rows` rows of `width` samples (contents are not cleared).
  void resize(int rows, int width) {
    rows_ = rows;
    width_ = width;
    data_.resize(static_cast<std::size_t>(rows) * width);
  }

  int rows() const { return rows_; }
  // Slot of image row y (y >= 0).
  T* row(int y) { return &data_[static_cast<std::size_t>(y % rows_) * width_]; }
  const T* row(int y) const { return &data_[static_cast<std::size_t>(y % rows_) * width_]; }
  // The ring as rows of an image of `height` rows.
  RowSpan<T> span(int height) const { return {data_.data(), width_, height, rows_}; }

 private:
  std::vector<T> data_;
  int rows_ = 1;
  int width_ = 0;
};

}  // namespace pt::fw
