// Entry point of the `calib` tool; everything lives in commands.cc.
#include "calib/commands.h"

int main(int argc, char** argv) { return station::calib::RunCalibCli(argc, argv); }
