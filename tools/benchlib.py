"""Shared by the tools/bench_*.py scripts: build, generate the dataset, page cache control."""
import os, subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "sssfactor")

def build():
    subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)

def dataset(directory, grid, kernel):
    """The generated benchmark dataset (veins layout), made once per (grid, kernel)."""
    os.makedirs(directory, exist_ok=True)
    path = os.path.join(directory, f"bench-{grid}-{kernel}.npy")
    if not os.path.exists(path):
        subprocess.run([BIN, "generate", "-o", path, "--grid", str(grid), "--kernel", str(kernel),
                        "--layout", "veins", "-q"], check=True)
    return path

def drop_cache(path):
    """Evicts the file from the page cache (posix_fadvise DONTNEED)."""
    fd = os.open(path, os.O_RDONLY)
    os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    os.close(fd)

def warm(path):
    """Reads the file once so it is in the page cache."""
    subprocess.run(["cat", path], stdout=subprocess.DEVNULL, check=True)
