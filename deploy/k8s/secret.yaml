# The shared token workers and monitors present to the master. Replace the value, or create the
# Secret from a file instead of applying this one:
#   kubectl create secret generic kinevo-token --from-file=token=./token
apiVersion: v1
kind: Secret
metadata:
  name: kinevo-token
  labels:
    app.kubernetes.io/name: kinevo
type: Opaque
stringData:
  token: REPLACE-WITH-A-LONG-RANDOM-TOKEN
