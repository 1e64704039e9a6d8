"""Camera and plane geometry shared by every stage: the pinhole model (depth ↔ organized
cloud) and the ground plane (signed height of points). numpy only."""
