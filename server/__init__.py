"""The console server side: FastAPI app, viser scene, telemetry fan-out, recorder and the rig adapter."""
