"""posecontrol: synthesize physically simulated motion with pose-control graphs."""
