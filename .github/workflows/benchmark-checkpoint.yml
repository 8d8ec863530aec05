# Evaluate a checkpoint on the benchmark (CPU) and gate it against a stored baseline result folder.
#
# The candidate is evaluated under the baseline's own protocol (suite, scenes, seeds, noise, camera,
# executor, backend and pybullet version are read from its summary.json), so the comparison is never
# refused for a setting this workflow chose. `grasp-bench compare` exits 0 (no gate failed), 1 (the
# candidate is worse beyond the margin) or 2 (the results cannot be compared, e.g. the baseline was made
# with another grasp_bench version: regenerate it). See docs/compare.md.
name: benchmark-checkpoint

on:
  workflow_dispatch:
    inputs:
      policy:
        description: "policy to evaluate (as in `grasp-bench list`)"
        default: "antipodal"
      checkpoint:
        description: "checkpoint file, a path in this repository (empty for a policy without weights)"
        default: ""
      baseline:
        description: "stored baseline result folder"
        default: "results/ci_baseline/antipodal"
      gate:
        description: "--fail-if-worse METRIC[:MARGIN]"
        default: "success_rate:0.05"
  pull_request:
    paths:
      - "checkpoints/**"
      - "policies/**"
      - "grasp_bench/**"

permissions:
  contents: read
  pull-requests: write

concurrency:
  group: benchmark-checkpoint-${{ github.ref }}
  cancel-in-progress: true

env:
  # On a pull request the inputs are empty: repository variables, then these defaults, apply.
  POLICY: ${{ inputs.policy || vars.BENCH_POLICY || 'antipodal' }}
  CHECKPOINT: ${{ inputs.checkpoint || vars.BENCH_CHECKPOINT || '' }}
  BASELINE: ${{ inputs.baseline || vars.BENCH_BASELINE || 'results/ci_baseline/antipodal' }}
  GATE: ${{ inputs.gate || vars.BENCH_GATE || 'success_rate:0.05' }}
  # pytorch-kinematics IK is several times faster single-threaded on small runners (robot/README.md).
  OMP_NUM_THREADS: "1"

jobs:
  benchmark:
    runs-on: ubuntu-latest
    timeout-minutes: 90
    steps:
      - uses: actions/checkout@v4
        with:
          lfs: true  # checkpoints may be stored with Git LFS

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: pyproject.toml

      - name: System libraries
        run: sudo apt-get update && sudo apt-get install -y libusb-1.0-0

      - name: Read the baseline's protocol
        id: protocol
        run: |
          test -f "$BASELINE/summary.json" || { echo "::error::no $BASELINE/summary.json; store a baseline first (docs/compare.md)"; exit 2; }
          python - <<'EOF' >> "$GITHUB_OUTPUT"
          import json, os
          s = json.load(open(os.path.join(os.environ["BASELINE"], "summary.json")))
          c = s["config"]
          print("suite=" + c["suite"])
          print("seeds=" + " ".join(str(x) for x in c["seeds"]))
          print("scenes=" + ("" if c.get("scenes") is None else " ".join(str(x) for x in c["scenes"])))
          print("noise=" + c["noise"])
          print("camera=" + c["camera"])
          print("executor=" + c["executor_mode"])
          print("backend=" + c["backend"])
          print("pybullet=" + (s["versions"].get("pybullet") or ""))
          print("grip_force=" + str(c.get("grip_force_n", "")))
          EOF

      - name: Install (CPU torch, then grasp-bench)
        run: |
          python -m pip install --upgrade pip
          pip install torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
          pip install .
          # the comparison refuses a different pybullet version: install the baseline's
          if [ -n "${{ steps.protocol.outputs.pybullet }}" ]; then pip install "pybullet==${{ steps.protocol.outputs.pybullet }}"; fi
          grasp-bench list

      - name: Evaluate the candidate
        run: |
          args=(--policy "$POLICY" --suite "${{ steps.protocol.outputs.suite }}"
                --seeds ${{ steps.protocol.outputs.seeds }}
                --noise "${{ steps.protocol.outputs.noise }}" --camera "${{ steps.protocol.outputs.camera }}"
                --executor "${{ steps.protocol.outputs.executor }}" --backend "${{ steps.protocol.outputs.backend }}"
                --out out/candidate --quiet)
          if [ -n "${{ steps.protocol.outputs.scenes }}" ]; then args+=(--scenes ${{ steps.protocol.outputs.scenes }}); fi
          if [ -n "${{ steps.protocol.outputs.grip_force }}" ]; then args+=(--grip-force "${{ steps.protocol.outputs.grip_force }}"); fi
          if [ -n "$CHECKPOINT" ]; then args+=(--checkpoint "$CHECKPOINT"); fi
          grasp-bench evaluate "${args[@]}"

      - name: Compare against the baseline
        id: compare
        run: |
          set +e
          grasp-bench compare "$BASELINE" out/candidate --fail-if-worse "$GATE" \
            --report-md report.md --report-json report.json
          rc=$?
          echo "rc=$rc" >> "$GITHUB_OUTPUT"
          if [ -f report.md ]; then cat report.md >> "$GITHUB_STEP_SUMMARY"; fi
          exit 0

      - name: Upload the report and the candidate's rows
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: benchmark-report
          path: |
            report.md
            report.json
            out/candidate/
          if-no-files-found: warn

      - name: Comment on the pull request
        if: github.event_name == 'pull_request' && hashFiles('report.md') != ''
        continue-on-error: true  # a fork's token cannot comment; the report is still in the artifact
        uses: actions/github-script@v7
        with:
          script: |
            const fs = require('fs');
            const marker = '<!-- grasp-bench-checkpoint-report -->';
            const body = marker + '\n' + fs.readFileSync('report.md', 'utf8');
            const { owner, repo } = context.repo;
            const issue_number = context.issue.number;
            const comments = await github.paginate(github.rest.issues.listComments, { owner, repo, issue_number });
            const previous = comments.find(c => c.body && c.body.startsWith(marker));
            if (previous) {
              await github.rest.issues.updateComment({ owner, repo, comment_id: previous.id, body });
            } else {
              await github.rest.issues.createComment({ owner, repo, issue_number, body });
            }

      - name: Gate
        run: |
          case "${{ steps.compare.outputs.rc }}" in
            0) echo "no regression beyond the gate ($GATE)";;
            1) echo "::error::the candidate is worse than the baseline beyond $GATE (report.md)"; exit 1;;
            *) echo "::error::the results could not be compared (see the compare step's log); regenerate $BASELINE if the protocol or versions changed"; exit 2;;
          esac
