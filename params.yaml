# reconbench parameters. Base values below are the `default` profile (CPU-sized: the whole pipeline in
# about 45 minutes on 2 cores). `profiles.<name>` holds overrides merged into the base sections;
# switch with `reconbench run --profile tiny|default|large` (rewrites the `profile:` line).
# Every profile lists every section (possibly `{}`) because DVC tracks `profiles.<name>.<section>`.
profile: default
seed: 0
# model families run by dataset@/train@/evaluate@ (registry: lib/reconbench/families/__init__.py)
families: []

flow:
  retries: 1              # a failed DVC stage is retried this many times by the Prefect flow
  retry_delay_s: 10
  cron: "0 3 * * *"       # schedule of `reconbench serve`
  deployment: reconbench-nightly
