# One training on the `depoint` RayCluster (k8s/raycluster.yaml): the fully centralized GRU-TD3 on the
# default scenario in the project's setting. The entrypoint runs in the image's repository root
# (/home/ray/rllib-depoint), so env/ and policies/ are the repository's files; the run folder goes to the
# shared runs volume, the MLflow run to the server in k8s/mlflow.yaml.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: depoint-train-parabolic-1d
  labels:
    app.kubernetes.io/name: depoint-train
    app.kubernetes.io/part-of: rllib-depoint
spec:
  clusterSelector:
    ray.io/cluster: depoint
  submissionMode: K8sJobMode
  entrypoint: >-
    depoint train --env env/parabolic_1d.yaml --policy policies/centralized.yaml --setting project
    --steps 30000 --seed 0 --no-progress --checkpoint-every-s 120
    --out runs/k8s/parabolic_1d_centralized_s0
  # the driver (local EnvRunner and learner) takes 2 CPUs on a worker, so the autoscaler starts one for it
  entrypointNumCpus: 2
  runtimeEnvYAML: |
    env_vars:
      MLFLOW_TRACKING_URI: http://mlflow:5000
  activeDeadlineSeconds: 14400
  shutdownAfterJobFinishes: false  # the cluster is shared (clusterSelector): never deleted by a job
