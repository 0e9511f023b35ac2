# telesar console: one process, one port. Same install steps as .ci/run (not built here:
# our machines have no Docker engine).
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 PIP_NO_CACHE_DIR=1 TELESAR_DATA_DIR=/data
# gcc and libc6-dev build the compiled tick (telesar.engine) at `pip install -e .`.
RUN apt-get update -q \
    && apt-get install -y -q --no-install-recommends libgl1 libglib2.0-0 gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*

# An unprivileged user runs the server; it owns only the data folder.
RUN useradd --create-home --uid 10001 telesar && mkdir -p /data && chown telesar:telesar /data

WORKDIR /app
COPY pyproject.toml setup.py README.md ./
COPY backend ./backend
COPY models ./models
COPY frontend_static ./frontend_static
RUN python -m venv /app/.venv \
    && /app/.venv/bin/python -m pip install -q --upgrade pip \
    && /app/.venv/bin/python -m pip install -q -e .

USER telesar
EXPOSE 8000
VOLUME ["/data"]
# Healthy while /api/health answers (python: the slim image has no curl).
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["/app/.venv/bin/python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=4).status == 200 else 1)"]
CMD ["/app/.venv/bin/telesar", "serve", "--host", "0.0.0.0", "--port", "8000"]
