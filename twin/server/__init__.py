"""The twin server: REST API and dashboard (FastAPI), the 3D view (viser), and the
state they share (parameter versions, live buffers, recordings, identification runs)."""
