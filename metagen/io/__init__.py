"""I/O room: the only code that touches files (STL/3MF via trimesh, JSON, CSV, PNG)."""
