// The `calib` command line (spec section 5): a thin layer that loads the
// files, calls the calibration library, prints the report and writes the
// output and its calibration card atomically.
#pragma once

namespace station::calib {

// Parses argv, runs one subcommand and returns the process exit code:
// 0 on success, 1 on bad input or a failed calibration (one line on stderr,
// no output file written).
int RunCalibCli(int argc, char** argv);

}  // namespace station::calib
