// PatternModel: the dot pattern a peer's emitter projects, as data.
//
// A model file describes a lattice (for the iPhone LiDAR: 576 dots) and named
// selections of it: the emission phases (one group of rows r mod 4 of every
// minigrid, 144 dots each, emitted at different times) and "all", the whole
// lattice in lattice order. A PatternModel is one selection. Each dot has a
// unit ray in the emitter frame (x right, y down, z forward, OpenCV convention),
// its place in the lattice (minigrid, row, column) and its emission phase index.
// Unit squares list four selection-dot indices in a fixed winding: top-left,
// top-right, bottom-right, bottom-left as seen from the emitter.
//
// Formats: "patterntrack-pattern/2" (dots carry "phase", phases carry "index",
// null for a selection of several phases) and "patterntrack-pattern/1" (one
// listed phase, no phase indices: every dot's phase is -1). Models are loaded
// from JSON files written by patterns/generate_*.py and are validated on load;
// any problem throws PatternModelError naming the file.
#pragma once

#include <Eigen/Core>
#include <array>
#include <stdexcept>
#include <string>
#include <vector>

namespace pt {

class PatternModelError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct PatternDot {
  int lattice_id = -1;    // index into the full lattice
  int minigrid_x = 0;     // minigrid column index (-1, 0, +1 for the iPhone)
  int minigrid_y = 0;     // minigrid row index
  int row = 0;            // row inside the minigrid
  int col = 0;            // column inside the minigrid
  Eigen::Vector2d plane;  // position on the emitter image plane, pitch units
  Eigen::Vector3d ray;    // unit ray, emitter frame
  int phase = -1;         // emission phase index (row % 4 for the iPhone), -1: not given
};

// A named selection of the lattice: one emission phase (index >= 0) or several
// (index -1, e.g. "all").
struct PatternPhase {
  std::string name;
  int index = -1;
  std::vector<int> lattice_ids;             // selection order
  std::vector<std::array<int, 4>> squares;  // corner indices into lattice_ids
};

class PatternModel {
 public:
  // Loads `path` and selects `phase` (empty: the file's default phase; "all" in a
  // format-2 file: the whole lattice).
  static PatternModel from_file(const std::string& path, const std::string& phase = "");
  // Parses JSON text; `origin` names the source in error messages.
  static PatternModel from_json_text(const std::string& text, const std::string& origin,
                                     const std::string& phase = "");

  const std::string& name() const { return name_; }
  const std::string& phase_name() const { return phase_name_; }
  const std::string& format() const { return format_; }
  const std::string& default_phase() const { return default_phase_; }
  // Every selection the file lists, in file order.
  const std::vector<PatternPhase>& phases() const { return phases_; }
  // The same file's model with another selection; throws PatternModelError when
  // there is no selection of that name.
  PatternModel select(const std::string& phase) const;
  // Emission phase indices of the lattice and of the selected dots (sorted, each
  // once); empty for a format-1 file.
  const std::vector<int>& lattice_phase_indices() const { return lattice_phase_indices_; }
  const std::vector<int>& phase_indices() const { return phase_indices_; }
  // Dots of the selected phase; a dot's index here is its "model dot id".
  const std::vector<PatternDot>& dots() const { return dots_; }
  // Unit squares of the selected phase, corner indices into dots().
  const std::vector<std::array<int, 4>>& squares() const { return squares_; }
  // The full lattice (all phases), for bookkeeping and model refinement.
  const std::vector<PatternDot>& lattice() const { return lattice_; }
  // Rays of the selected phase as a 3 x N matrix, emitter frame.
  const Eigen::Matrix3Xd& rays() const { return rays_; }
  std::size_t size() const { return dots_.size(); }

 private:
  std::string name_;
  std::string origin_;
  std::string format_;
  std::string default_phase_;
  std::string phase_name_;
  std::vector<PatternPhase> phases_;
  std::vector<int> lattice_phase_indices_;
  std::vector<int> phase_indices_;
  std::vector<PatternDot> lattice_;
  std::vector<PatternDot> dots_;
  std::vector<std::array<int, 4>> squares_;
  Eigen::Matrix3Xd rays_;
};

}  // namespace pt
