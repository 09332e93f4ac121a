# LumenForce service in a container, installed with the README's steps. Build from the
# repository root:  docker build -f docker/Dockerfile -t lumenforce .
# Run on the digital twin:  docker run -p 8000:8000 -v lumenforce-data:/data lumenforce
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends libglib2.0-0 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY .ci/constraints.txt ./.ci/constraints.txt
COPY backend ./backend
COPY frontend ./frontend
COPY migrations ./migrations
RUN python -m pip install --no-cache-dir -c .ci/constraints.txt -e .
# compile the numba kernels into their on-disk cache now, not at the first analysed frame
RUN python -c "from lumenforce.core.fem.kernels import warm_up; warm_up()" \
 && python -c "from lumenforce.sim.wall_kernel import warm_up; warm_up()"
# inside the container the service must listen on all interfaces; the port mapping decides
# who reaches it
ENV LUMENFORCE_SERVER__HOST='"0.0.0.0"' \
    LUMENFORCE_SERVER__DATA_DIR='"/data"'
VOLUME ["/data"]
EXPOSE 8000
# liveness needs no token: {"status": "ok"} once the service listens
HEALTHCHECK --interval=10s --timeout=3s --start-period=60s --retries=3 CMD python -c \
    "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2)"
ENTRYPOINT ["lumenforce"]
CMD ["serve"]
