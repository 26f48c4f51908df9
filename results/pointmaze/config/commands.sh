# 2026-12-17T17:02:51Z d68ebb2 (uncommitted changes)
# run.sh: scripts/run.sh --env PointMaze_UMaze-v3 --tasks replay/tasks/point-maze.toml --max-env-steps 100000 --eval-every 5000 --seed 0 --run-dir runs/pointmaze
target/release/replay serve --listen 127.0.0.1:50051 --data-dir runs/pointmaze/replay --seed 0 --tasks replay/tasks/point-maze.toml 
target/release/learner --replay http://127.0.0.1:50051 --listen 127.0.0.1:50052 --env PointMaze_UMaze-v3 --run-dir runs/pointmaze --max-env-steps 100000 --seed 0 
/work/main/.venv/bin/ker-actor --env PointMaze_UMaze-v3 --replay 127.0.0.1:50051 --learner 127.0.0.1:50052 --processes 1 --envs 2 --seed 0 --transport grpc --actor-id train --progress-interval 30 
/work/main/.venv/bin/ker-actor --env PointMaze_UMaze-v3 --replay 127.0.0.1:50051 --learner 127.0.0.1:50052 --eval --envs 10 --eval-every 5000 --eval-log runs/pointmaze/eval.csv --seed 100000 --transport grpc --actor-id eval --progress-interval 60 
