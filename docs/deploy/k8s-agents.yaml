# Standing simulation capacity for a lab: a Deployment of `hssv agent` pods. Each pod takes
# as many simulated runs at once as it has CPUs (--slots); scale with
#   kubectl scale deployment/hssv-agents --replicas=N
# A pod that dies loses its leases after the server's [agents] lease_s (10 s by default) and
# its runs go back to the queue; nothing is lost. The token is an agent token
# (`hssv token create --role agent --name k8s`) stored as a Secret:
#   kubectl create secret generic hssv-agent-token --from-literal=token=hssv_...
apiVersion: apps/v1
kind: Deployment
metadata:
  name: hssv-agents
  labels: {app: hssv-agent}
spec:
  replicas: 4
  selector:
    matchLabels: {app: hssv-agent}
  template:
    metadata:
      labels: {app: hssv-agent}
    spec:
      terminationGracePeriodSeconds: 30
      containers:
        - name: agent
          image: registry.lab.example/hssv:latest   # an image with the hssv binary
          args:
            - agent
            - --server=http://hssv.lab.svc.cluster.local:8080
            - --slots=4
            - --work-dir=/work
          env:
            - name: HSSV_TOKEN
              valueFrom:
                secretKeyRef: {name: hssv-agent-token, key: token}
          resources:
            requests: {cpu: "4", memory: 1Gi}
            limits: {cpu: "4", memory: 2Gi}
          volumeMounts:
            - {name: work, mountPath: /work}
      volumes:
        - name: work
          emptyDir: {}
