# The suite on CI: lint, then the whole of `make test` split into SHARDS jobs by the
# committed durations (`make test SHARD=k/N`, N = the matrix's size, pytest-split; see README "CI"), then one
# job that merges the shards' JUnit files into a summary table. Every command is a
# Makefile target, so the packages, the build and the split are the Makefile's own.
name: ci

on:
  push:
    branches: [main]
  pull_request:
  workflow_dispatch:

permissions:
  contents: read

concurrency:
  group: ci-${{ github.ref }}
  cancel-in-progress: true

jobs:
  lint:
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-go@v5
        with:
          go-version: "1.24"
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: make lint (ruff, actionlint)
        run: make lint

  test:
    name: test ${{ matrix.shard }}/${{ strategy.job-total }}
    runs-on: ubuntu-24.04
    # Debian 12, as the Makefile's package names are
    container: debian:bookworm
    timeout-minutes: 60
    strategy:
      fail-fast: false
      matrix:
        shard: [1, 2, 3, 4]
    steps:
      - name: tools to check out and run make
        run: |
          apt-get update -q
          DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
            ca-certificates git make python3 python3-venv
      - uses: actions/checkout@v4
      - name: restore the virtual environment
        id: venv
        uses: actions/cache@v4
        with:
          path: .venv
          key: venv-bookworm-${{ hashFiles('pyproject.toml') }}
      - name: keep the restored venv (checkout made pyproject.toml newer than its stamp)
        if: steps.venv.outputs.cache-hit == 'true'
        run: touch .venv/.stamp
      - name: Debian packages (make deps)
        run: make deps
      - name: build (make all firmware-m4 fuzz-build)
        run: make all firmware-m4 fuzz-build
      - name: make test SHARD=${{ matrix.shard }}/${{ strategy.job-total }}
        run: make test SHARD=${{ matrix.shard }}/${{ strategy.job-total }} PIVOTRIG_OUT=out/items
      - name: gather the failing items' output folders
        if: failure()
        run: .venv/bin/python -m pivotrig.ci failed-outputs out/junit/*.xml --copy-to out/failed
      - name: upload the failing items' bags, plots and reports
        if: failure()
        uses: actions/upload-artifact@v4
        with:
          name: failed-items-${{ matrix.shard }}
          path: out/failed/
          if-no-files-found: ignore
      - name: upload the JUnit XML
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: junit-${{ matrix.shard }}
          path: out/junit/*.xml
          if-no-files-found: warn

  summary:
    needs: test
    if: always()
    runs-on: ubuntu-24.04
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - uses: actions/download-artifact@v4
        with:
          pattern: junit-*
          path: junit
      - name: merge the shards' JUnit files into the job summary
        run: |
          python -m pip install -q junitparser
          PYTHONPATH=rig python -m pivotrig.ci summary junit/*/*.xml \
            --merged junit/merged.xml --output "$GITHUB_STEP_SUMMARY"
      - uses: actions/upload-artifact@v4
        with:
          name: junit-merged
          path: junit/merged.xml
