"""The project's performance report (`semg bench`): one module a section.

Everything is measured in one process run; medians and p99 over many repetitions; no number
here is asserted by a test (tests/app/test_bench.py checks the report's shape and that the MPC
variants give the same answers).

1. `stages`: control tick breakdown at 2,000 beams: stiffness, costmap update, closest
   obstacle, NT-Bug, reference, MPC, safety, the rest of the tick, total (a loop fed fresh
   simulator scans).
2. `mpc`: the MPC side by side on one sequence of problems: the project's path (OSQP built
   once, updated, warm-started), a fresh OSQP problem every tick, cvxpy re-solving a
   parametrised problem every tick (the `bench` extra; skipped when cvxpy is missing), and the
   closed-form unconstrained minimiser (the floor). Ratios to the project's time and the largest
   difference between the solutions (the constraints are inactive on these problems, so all
   four answers coincide).
3. `scaling`: tick time vs beams, costmap window, costmap resolution and MPC horizon, with the
   growth of the stage that scales (log-log slope) next to what the algorithm implies.
4. `simulator`: raycast per scan vs beams and obstacle count; realtime factor per scenario.
5. `emg`: stiffness samples per second over a chunk (eqs 1-3 vectorised); gesture
   classification per window (features + LDA, core.gestures) and the live classifier step.
6. `console`: the real-time loop with 0, 1 and 3 headless websocket clients on the viser page:
   ticks per second held, missed deadlines, UI frames per second; and the free-running tick
   rate with the same clients attached.
7. `suite`: `suite_wall_s`, the suite (app.suite.run_suite) over the built-in scenarios, all
   four planner x variant combinations, figures included (quick: `open` only, named in the
   output); and `write_profile`, a cProfile (pstats) of one headless `l_shape` run.
8. `study`: the first worlds of the seed-0 operator study under the default conditions, run
   in this process: realtime factor per core (simulated time / CPU time) and the wall time that
   projects for the committed 1,000-world study on the cores a study uses.
9. `hardware`: decoder throughput, scan-to-command latency and driver CPU against the
   emulators (also `python -m app.bench.hardware`).
10. `network`: ROS 2 over DDS (`ros2`: /scan arrival -> /cmd_vel, CPU of the DDS path; loopback
    only) and the EMG sources (`emg_sources`: the Cyton decoder's throughput, and the LSL path's
    latency and CPU, measured only inside tests/netns.sh's private network namespace).

`run.run_bench` runs the sections in order into one dictionary (the `--json` object);
`report.print_report` prints it as markdown tables; `stats` holds the summaries they share.
"""
