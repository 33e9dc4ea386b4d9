# syntax=docker/dockerfile:1
# Image for the Ray head, the Ray workers, the RayJob submitters and the MLflow server in k8s/.
# Ray and torch are pinned to the versions in pyproject.toml and constraints.txt;
# tests/test_k8s_manifests.py checks that they agree (and that k8s/ uses this image and rayVersion).
#
#   docker build -t rllib-depoint:0.1.0 .
#   docker build -t rllib-depoint:0.1.0-gpu --build-arg RAY_IMAGE_VARIANT=gpu \
#       --build-arg TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128 .     # the optional GPU worker group
ARG RAY_VERSION=2.61.0
ARG PYTHON_TAG=py311
ARG RAY_IMAGE_VARIANT=cpu
FROM rayproject/ray:${RAY_VERSION}-${PYTHON_TAG}-${RAY_IMAGE_VARIANT}

ARG RAY_VERSION=2.61.0
ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

# the repository root: the RayJob entrypoints' relative paths (env/, policies/, tune/) resolve here, and the
# RayCluster's containers start Ray in this folder (workingDir), which is where job entrypoints run
WORKDIR /home/ray/rllib-depoint

# torch first, from the CPU (or CUDA) wheel index, so that the project's install does not pull another build
RUN pip install --no-cache-dir --index-url "${TORCH_INDEX_URL}" "torch==${TORCH_VERSION}"

COPY --chown=ray:users . .
# editable: the package finds env/, policies/ and tune/ beside its source, as in a checkout
RUN pip install --no-cache-dir -c constraints.txt -e . \
    && python -c "import ray, torch; assert ray.__version__ == '${RAY_VERSION}', ray.__version__; \
assert torch.__version__.split('+')[0] == '${TORCH_VERSION}', torch.__version__" \
    && depoint --help > /dev/null \
    && mkdir -p runs

ENV MPLBACKEND=Agg \
    PYTHONUNBUFFERED=1
