# A sweep as a Kubernetes Indexed Job: one shard per completion index.
#
#   kubectl create configmap auv-plan --from-file=plan.toml=examples/sweep/remus-robustness.toml
#   kubectl apply -f examples/cluster/k8s-indexed-job.yaml
#   # when the job has completed, merge from any pod that mounts the volume:
#   auv sweep merge /sweep
#
# Kubernetes sets JOB_COMPLETION_INDEX in every pod of an Indexed Job; AUV_SHARD_COUNT
# must equal `completions`. Each pod writes part-IIIII-of-NNNNN.parquet and its manifest
# atomically into the shared volume, so a retried pod replaces its part and never leaves
# a partial one. The image needs only the `auv` binary (`cargo build --release`).
apiVersion: batch/v1
kind: Job
metadata:
  name: auv-sweep
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: auv
          image: registry.example.invalid/auv:0.1.0
          command: ["auv", "sweep", "/plan/plan.toml", "--out", "/sweep", "--threads", "2", "--quiet"]
          env:
            - name: AUV_SHARD_COUNT
              value: "8"
          resources:
            requests: { cpu: "2", memory: 1Gi }
            limits: { cpu: "2", memory: 2Gi }
          volumeMounts:
            - { name: plan, mountPath: /plan, readOnly: true }
            - { name: sweep, mountPath: /sweep }
      volumes:
        - name: plan
          configMap: { name: auv-plan }
        - name: sweep
          persistentVolumeClaim: { claimName: auv-sweep }
