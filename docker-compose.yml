# redis + api + worker (scale it: `docker compose up --scale worker=4`) + beat,
# sharing one volume for the job store. Set RUNOUT_API_KEYS (office=key,...) in .env.
x-runout: &runout
  build: .
  image: runout:latest
  environment:
    RUNOUT_REDIS_URL: redis://redis:6379/0
    RUNOUT_JOB_STORE: /data/jobs
    RUNOUT_API_KEYS: ${RUNOUT_API_KEYS:?set RUNOUT_API_KEYS, e.g. office=key}
    RUNOUT_MAX_UPLOAD_MB: ${RUNOUT_MAX_UPLOAD_MB:-200}
    RUNOUT_MAX_CELLS: ${RUNOUT_MAX_CELLS:-4000000}
    RUNOUT_MAX_PARTICLES: ${RUNOUT_MAX_PARTICLES:-200000}
    RUNOUT_MAX_END_TIME_S: ${RUNOUT_MAX_END_TIME_S:-3600}
    RUNOUT_MAX_FRAMES: ${RUNOUT_MAX_FRAMES:-10000}
    RUNOUT_RATE_LIMIT: ${RUNOUT_RATE_LIMIT:-120}
  volumes:
    - jobs:/data/jobs
  depends_on:
    redis:
      condition: service_healthy
  restart: unless-stopped

services:
  redis:
    image: redis:7-alpine
    # AOF keeps queued tasks across a restart; jobs and schedules live in the job store and
    # survive a Redis restart without it (the workers' sweep queues lost tasks again)
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  api:
    <<: *runout
    command: ["runout", "serve", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "8000:8000"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 3s
      retries: 5

  worker:
    <<: *runout
    command: ["runout", "worker", "--concurrency", "1"]
    stop_grace_period: 60s

  beat:
    <<: *runout
    command: ["runout", "beat"]

volumes:
  jobs:
  redis:
