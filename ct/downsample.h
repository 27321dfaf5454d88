// A coarser copy of a CT volume, for renders that cannot resolve its voxels
// (C-arm previews cast rays a few voxels apart).
#pragma once

#include <Eigen/Core>

#include "ct/volume.h"

namespace station::ct {

// The volume averaged over blocks of factors.x() x factors.y() x factors.z()
// voxels (a box filter, so line integrals through it match the original's
// to the blocks' resolution). The grid keeps the direction; spacing grows by
// the factors and voxel (0, 0, 0) sits at the centre of the first block.
// Trailing partial blocks are averaged as if the missing voxels were air
// (-1000 HU), which is what a renderer sees outside the grid. Precondition
// (STATION_CHECK): every factor in 1..8.
Volume DownsampleVolume(const Volume& volume, const Eigen::Vector3i& factors);

// Per axis, the block size that brings the voxel spacing closest to
// `target_mm` (rounded ratio, 1..max_factor): DownsampleVolume's factors for
// rays `target_mm` apart.
Eigen::Vector3i DownsampleFactors(const Volume& volume, double target_mm, int max_factor = 4);

}  // namespace station::ct
