"""The app's benchmarks and probes: the scene update (`scene`), the real app on a real mission
(`mission`), a browser's frame rate (`browser_fps`) and a scripted websocket client (`probe`)."""
