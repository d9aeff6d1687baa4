"""File formats: PFM disparity maps, images, colour maps."""
