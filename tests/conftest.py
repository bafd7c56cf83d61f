import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # headless pygame for render tests
os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")
