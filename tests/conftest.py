import os

# pygame warns on every import without it; rendering itself is offscreen (render_mode="rgb_array").
os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")
