# A Ray Tune + Optuna sweep over the network settings (tune/network.yaml) on the `depoint` RayCluster.
# The Tune driver runs on the head (it needs no CPU); each trial is placed on a CPU worker, which the
# autoscaler adds up to the group's maxReplicas. The sweep folder is on the shared runs volume, so trials
# checkpoint from any worker and `depoint sweep --resume runs/sweeps/network` continues a stopped sweep.
apiVersion: ray.io/v1
kind: RayJob
metadata:
  name: depoint-sweep-network
  labels:
    app.kubernetes.io/name: depoint-sweep
    app.kubernetes.io/part-of: rllib-depoint
spec:
  clusterSelector:
    ray.io/cluster: depoint
  submissionMode: K8sJobMode
  entrypoint: >-
    depoint sweep tune/network.yaml --trials 32 --concurrent 8
    --out runs/sweeps/network
  runtimeEnvYAML: |
    env_vars:
      MLFLOW_TRACKING_URI: http://mlflow:5000
  activeDeadlineSeconds: 43200
  shutdownAfterJobFinishes: false
