# runout: API, worker and beat share this image (the command picks the role).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    NUMBA_CACHE_DIR=/tmp/numba-cache \
    RUNOUT_JOB_STORE=/data/jobs

WORKDIR /app
COPY pyproject.toml README.md* ./
COPY engine ./engine
COPY service ./service
COPY worker ./worker
RUN pip install . \
    && useradd --create-home --uid 1000 runout \
    && mkdir -p /data/jobs /tmp/numba-cache \
    && chown -R runout:runout /data /tmp/numba-cache

USER runout
VOLUME ["/data/jobs"]
EXPOSE 8000
CMD ["runout", "serve", "--host", "0.0.0.0", "--port", "8000"]
