# The Ray cluster the RayJobs in this folder run on (they select it by its name, `depoint`):
# a head that schedules no work itself, an autoscaling CPU worker group, and an optional GPU group
# (0 replicas; the autoscaler starts one only for work that asks for a GPU).
# Token authentication is on: KubeRay keeps the token in the Secret `depoint` and hands it to every Ray
# container and to the RayJob submitters.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: depoint-runs
  labels:
    app.kubernetes.io/name: depoint-runs
    app.kubernetes.io/part-of: rllib-depoint
spec:
  # shared by the head and every worker at the same path: a training's run folder is written where its
  # driver runs, and a sweep's trials checkpoint from any worker (Ray Tune needs shared storage on several
  # nodes). Needs a ReadWriteMany storage class (NFS, CephFS, a cloud file store); see k8s/README.md.
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 50Gi
---
apiVersion: ray.io/v1
kind: RayCluster
metadata:
  name: depoint
  labels:
    app.kubernetes.io/name: depoint
    app.kubernetes.io/part-of: rllib-depoint
spec:
  rayVersion: "2.61.0"
  authOptions:
    mode: token
  enableInTreeAutoscaling: true
  autoscalerOptions:
    upscalingMode: Default
    idleTimeoutSeconds: 300
    resources:
      requests:
        cpu: 250m
        memory: 512Mi
      limits:
        cpu: 500m
        memory: 1Gi
  headGroupSpec:
    rayStartParams:
      num-cpus: "0"             # no tasks, actors or trials on the head: it keeps GCS, the dashboard, the drivers
      dashboard-host: "0.0.0.0"  # inside the pod, for the head Service (depoint-head-svc); token-authenticated
    template:
      metadata:
        labels:
          app.kubernetes.io/part-of: rllib-depoint
      spec:
        securityContext:
          fsGroup: 100
        containers:
          - name: ray-head
            image: rllib-depoint:0.1.0
            workingDir: /home/ray/rllib-depoint
            env:
              - name: MLFLOW_TRACKING_URI
                value: http://mlflow:5000
            ports:
              - name: gcs-server
                containerPort: 6379
              - name: dashboard
                containerPort: 8265
              - name: client
                containerPort: 10001
            resources:
              requests:
                cpu: "2"
                memory: 8Gi
              limits:
                cpu: "2"
                memory: 8Gi
            volumeMounts:
              - name: runs
                mountPath: /home/ray/rllib-depoint/runs
        volumes:
          - name: runs
            persistentVolumeClaim:
              claimName: depoint-runs
  workerGroupSpecs:
    - groupName: cpu
      replicas: 1
      minReplicas: 0
      maxReplicas: 8
      rayStartParams: {}
      template:
        metadata:
          labels:
            app.kubernetes.io/part-of: rllib-depoint
        spec:
          securityContext:
            fsGroup: 100
          containers:
            - name: ray-worker
              image: rllib-depoint:0.1.0
              workingDir: /home/ray/rllib-depoint
              env:
                - name: MLFLOW_TRACKING_URI
                  value: http://mlflow:5000
              resources:
                requests:
                  cpu: "4"
                  memory: 8Gi
                limits:
                  cpu: "4"
                  memory: 8Gi
              volumeMounts:
                - name: runs
                  mountPath: /home/ray/rllib-depoint/runs
          volumes:
            - name: runs
              persistentVolumeClaim:
                claimName: depoint-runs
    - groupName: gpu
      replicas: 0
      minReplicas: 0
      maxReplicas: 2
      rayStartParams: {}
      template:
        metadata:
          labels:
            app.kubernetes.io/part-of: rllib-depoint
        spec:
          securityContext:
            fsGroup: 100
          tolerations:
            - key: nvidia.com/gpu
              operator: Exists
              effect: NoSchedule
          containers:
            - name: ray-worker
              image: rllib-depoint:0.1.0-gpu  # built with --build-arg RAY_IMAGE_VARIANT=gpu (see Dockerfile)
              workingDir: /home/ray/rllib-depoint
              env:
                - name: MLFLOW_TRACKING_URI
                  value: http://mlflow:5000
              resources:
                requests:
                  cpu: "8"
                  memory: 32Gi
                  nvidia.com/gpu: 1
                limits:
                  cpu: "8"
                  memory: 32Gi
                  nvidia.com/gpu: 1
              volumeMounts:
                - name: runs
                  mountPath: /home/ray/rllib-depoint/runs
          volumes:
            - name: runs
              persistentVolumeClaim:
                claimName: depoint-runs
