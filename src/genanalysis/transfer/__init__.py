"""Transfer of labels, keypoints and per-point attributes between shapes through Stage III matches."""
