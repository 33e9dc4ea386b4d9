# MLflow tracking server with persistent storage: the sqlite store and the artifacts live on one volume.
# The RayCluster's pods and the RayJobs point at it through MLFLOW_TRACKING_URI=http://mlflow:5000
# (the Service below, in the same namespace). One worker: sqlite allows one writer process.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: mlflow-data
  labels:
    app.kubernetes.io/name: mlflow
    app.kubernetes.io/part-of: rllib-depoint
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 20Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: mlflow
  labels:
    app.kubernetes.io/name: mlflow
    app.kubernetes.io/part-of: rllib-depoint
spec:
  replicas: 1
  strategy:
    type: Recreate  # the ReadWriteOnce volume and sqlite: never two servers at once
  selector:
    matchLabels:
      app.kubernetes.io/name: mlflow
  template:
    metadata:
      labels:
        app.kubernetes.io/name: mlflow
        app.kubernetes.io/part-of: rllib-depoint
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 1000  # the image's `ray` user
        fsGroup: 100     # its group `users`: the volume is writable for it
      containers:
        - name: mlflow
          image: rllib-depoint:0.1.0
          command: [mlflow, server]
          args:
            - --host=0.0.0.0  # inside the pod: reached only through the Service (and the NetworkPolicy below)
            - --port=5000
            - --backend-store-uri=sqlite:////mlflow/mlflow.db
            - --artifacts-destination=/mlflow/artifacts
            - --workers=1
            # Host headers the server answers (DNS-rebinding guard): the Service's names, and a port-forward
            - --allowed-hosts=mlflow:5000,mlflow,localhost:5000,127.0.0.1:5000
          env:
            - name: MLFLOW_SERVER_ENABLE_JOB_EXECUTION
              value: "false"
          ports:
            - name: http
              containerPort: 5000
          readinessProbe:
            httpGet:
              path: /health
              port: http
            initialDelaySeconds: 10
            periodSeconds: 5
          livenessProbe:
            httpGet:
              path: /health
              port: http
            initialDelaySeconds: 60
            periodSeconds: 20
          resources:
            requests:
              cpu: 500m
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 2Gi
          volumeMounts:
            - name: data
              mountPath: /mlflow
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: mlflow-data
---
apiVersion: v1
kind: Service
metadata:
  name: mlflow
  labels:
    app.kubernetes.io/name: mlflow
    app.kubernetes.io/part-of: rllib-depoint
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: mlflow
  ports:
    - name: http
      port: 5000
      targetPort: http
---
# Only the Ray pods of the `depoint` cluster reach the server (kubectl port-forward still works: it does not
# pass through the pod network). Needs a CNI that enforces NetworkPolicy; without one it is a no-op.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: mlflow
  labels:
    app.kubernetes.io/name: mlflow
    app.kubernetes.io/part-of: rllib-depoint
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: mlflow
  policyTypes: [Ingress]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              ray.io/cluster: depoint
      ports:
        - protocol: TCP
          port: 5000
