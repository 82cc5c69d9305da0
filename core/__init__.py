"""The method, without bpy: plain numpy arrays in and out."""
