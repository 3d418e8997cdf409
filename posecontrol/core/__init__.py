"""The synthesis engine: numpy + mujoco only, never bpy."""
