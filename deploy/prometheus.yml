# Prometheus scrape configuration for deploy/local.sh (which fills in the targets:
# every armada process's /metrics). For other setups, list your processes' metrics
# addresses (`--metrics-addr HOST:PORT`) under static_configs.
global:
  scrape_interval: 5s
  evaluation_interval: 5s
scrape_configs:
  - job_name: armada
    static_configs:
      - targets: __TARGETS__
