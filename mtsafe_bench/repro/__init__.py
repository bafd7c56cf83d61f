"""The paper's experiments: their catalogue, the jobs that run them on a process pool or Ray, the
claims decided from their results, and the published front page. The top layer below the CLI."""
