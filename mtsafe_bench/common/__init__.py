"""Small tools every layer may use (a process pool with progress, matplotlib set-up, atomic file
writes); they import nothing else of the package."""
