# The orgsearch image: every service (world, agent, worker, router) and the CLI.
FROM python:3.11-slim
WORKDIR /app
COPY . /app
RUN pip install --no-cache-dir /app
ENV PYTHONUNBUFFERED=1
CMD ["orgsearch", "--help"]
