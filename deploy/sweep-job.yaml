# A wipcar Monte-Carlo sweep as a Kubernetes Indexed Job: pod I runs shard I of K
# (JOB_COMPLETION_INDEX is I, 0-based, which is what `study sweep --shard I/K` takes) and writes
# it to /results/<sweep>/shards/I on a shared volume; when the Job completes, merge the shards:
#
#   wipcar-gateway study merge /results/<sweep>/shards/* --out /results/<sweep>
#
# (from any pod that mounts the volume; the merge refuses a missing, repeated or foreign shard).
# Set WIPCAR_SHARDS to spec.completions (tests/python/sweep_k8s_job.py checks that, and runs this
# container command for every index against a one-process sweep). The image is any image with
# wipcar-gateway on PATH (e.g. built from `cargo build --release -p wipcar-gateway`); pin it by
# digest (image: REGISTRY/wipcar-gateway@sha256:...): every shard records the binary's digest
# and the merge refuses shards of two builds, as a retried pod that pulled a newer `latest`
# would give. The claim must be ReadWriteMany (pods on several nodes write to it).
apiVersion: batch/v1
kind: Job
metadata:
  name: wipcar-sweep
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimitPerIndex: 2
  maxFailedIndexes: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: sweep
          image: wipcar-gateway:latest
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
            limits:
              memory: 512Mi
          env:
            - name: WIPCAR_SWEEP
              value: sweep-seed-1
            - name: WIPCAR_CASES
              value: "10000"
            - name: WIPCAR_SEED
              value: "1"
            - name: WIPCAR_SHARDS
              value: "16"
            - name: WIPCAR_EXTRA
              value: ""
          command: ["/bin/sh", "-c"]
          args:
            - >-
              exec wipcar-gateway study sweep
              --cases "$WIPCAR_CASES" --seed "$WIPCAR_SEED"
              --shard "$JOB_COMPLETION_INDEX/$WIPCAR_SHARDS" --jobs 1 --quiet $WIPCAR_EXTRA
              --out "/results/$WIPCAR_SWEEP/shards/$JOB_COMPLETION_INDEX"
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: wipcar-sweep-results
