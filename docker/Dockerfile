# pfemx on Debian's own DOLFINx 0.11 (Debian unstable: Python 3.14, Open MPI).
# Not built by CI (no Docker engine there); build it yourself:
#   docker build -f docker/Dockerfile -t pfemx .
#   docker run --rm -v "$PWD/results:/work/results" pfemx \
#       mpiexec --allow-run-as-root -n 2 pfemx run demos/cook_membrane/cook.toml --out results/cook
FROM debian:unstable-slim

ENV DEBIAN_FRONTEND=noninteractive \
    OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    OMP_NUM_THREADS=1

# FFCx's JIT compiles forms at run time: it needs a C compiler and the Python headers.
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-dolfinx python3-gmsh python3-meshio python3-scipy python3-matplotlib \
        python3-pip python3-pytest python3-dev gcc openmpi-bin \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /work
COPY . /work
# --no-deps: every dependency comes from Debian; the "wheel" extra is for the PyPI route only.
RUN python3 -m pip install --no-deps --break-system-packages --no-build-isolation . \
    && python3 -c "import pfemx.simulation, pfemx.forms; print('pfemx on DOLFINx', __import__('dolfinx').__version__)"

CMD ["python3", "-m", "pytest", "-q", "tests"]
