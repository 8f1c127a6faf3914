# A campaign as a Kubernetes Indexed Job: pod k (JOB_COMPLETION_INDEX = k − 1) runs shard k/N into
# the shared volume; when the Job completes, merge the shards:
#
#     kubectl apply -f docs/cluster/campaign-job.yaml
#     kubectl wait --for=condition=complete job/mluas-campaign --timeout=2h
#     kubectl run merge --rm -i --image=mluas:latest --overrides='<the same volume>' -- \
#         mluas-server campaign merge /data/mass_wind/shard-{1..8}-of-8 --out /data/mass_wind/merged
#
# The image is the repository's docker/Dockerfile; the campaign file is in a ConfigMap.
apiVersion: batch/v1
kind: Job
metadata:
  name: mluas-campaign
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 4
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: shard
          image: mluas:latest
          command: ["/bin/sh", "-c"]
          args:
            - >-
              k=$((JOB_COMPLETION_INDEX + 1));
              exec mluas-server campaign --config /campaign/campaign.toml
              --out /data/mass_wind/shard-$k-of-8 --shard $k/8 --jobs 2
          resources:
            requests: { cpu: "2", memory: 512Mi }
          volumeMounts:
            - { name: campaign, mountPath: /campaign }
            - { name: data, mountPath: /data }
      volumes:
        - name: campaign
          configMap: { name: mluas-campaign }
        - name: data
          persistentVolumeClaim: { claimName: mluas-data }
