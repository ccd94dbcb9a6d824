// PoseOptions: every setting of the pose estimator and the tracker, described
// once.
//
// option_fields() is the one table of the settings: name, unit, limits and a
// line of help per field, with access to its member. The Python binding builds
// patterntrack.PoseOptions from it, and validate() checks a PoseOptions against
// it, so a setting cannot be exposed without limits or checked in two ways.
// Names are flat and unique across both parts: estimator passes are prefixed
// (fast_, thorough_), candidate squares squares_, the final refinement refine_
// (its noise model is the one of the whole estimator) and the per-square quick
// refinement quick_.
#pragma once

#include <cstddef>
#include <string>
#include <variant>
#include <vector>

#include "patterntrack/pose/pose_estimator.h"
#include "patterntrack/pose/tracker.h"

namespace pt::pose {

struct PoseOptions {
  EstimatorOptions estimator;
  TrackerOptions tracker;
};

using OptionRef = std::variant<int*, std::size_t*, double*, bool*>;

struct OptionField {
  const char* name;
  const char* unit;  // "" for counts and flags
  double lo, hi;     // limits, inclusive unless lo_open
  bool lo_open;      // lo itself is refused (a value must be > lo)
  const char* help;
  OptionRef (*member)(PoseOptions&);
};

// The table, in the order of the structs.
const std::vector<OptionField>& option_fields();

// The field named `name`, or nullptr.
const OptionField* find_option(const std::string& name);

// Current value of a field as a double (flags 0 or 1).
double option_value(const OptionField& f, PoseOptions& o);

// Sets a field; throws std::invalid_argument naming the field, its limits and unit
// when value is NaN, infinite, outside the limits, or not an integer for a count.
void set_option(const OptionField& f, PoseOptions& o, double value);

// Checks every field and the relations between fields (a pass's min_squares at most
// its max_squares, min_points at most max_points, the corner angle range ordered);
// throws std::invalid_argument naming the first field that breaks them.
void validate(const PoseOptions& o);

// Every estimator setting of `o` checked as validate() does.
void validate(const EstimatorOptions& o);

}  // namespace pt::pose
