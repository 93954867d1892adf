"""The torch-free simulator: the Gymnasium env, its physics, camera, top-down map, world prefetch,
the motion primitives and the pictures of frames and worlds (the worlds are in rlnav.world)."""
