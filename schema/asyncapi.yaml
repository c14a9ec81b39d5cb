asyncapi: 3.1.0
id: urn:wikaf:positioning-service:websocket
info:
  title: WiKaF positioning service, WebSocket protocol
  version: 1.0.0
  description: |
    The WebSocket side of the service: on the REST port (schema/openapi.yaml), with the same keys,
    sessions and rate limits. Text messages, one JSON object each.

    Authentication: the upgrade request's `Authorization: Bearer <key>` header (a wrong key refuses
    the upgrade with a 401 problem), or a first message `auth`, answered `ready`. A connection that
    has not authenticated within `--ws-auth-timeout-s` (5 s) is closed with code 1008
    ("authentication timeout"). Every message of an authenticated connection takes a token from its
    key's bucket, the one its REST requests use: when it is empty the message is not handled and
    the answer is an `error` with status 429 and `retry_after_s`. The key is looked up again for
    every message and for every estimate pushed to a subscriber, so a revoked key loses its rights
    at once. A second `auth` starts afresh, without the attachment or feed of the previous key.

    Errors are `error` messages (status and code as in the REST API's problems); the connection
    stays open. Close codes: 1008 "authentication timeout"; 1008 "too slow" when the messages not
    yet sent exceed `--ws-queue-max-bytes` (1 MiB); 1011 "internal error"; 1012 "session moved to
    another node; reconnect" (a cluster: the session's stream now belongs to another node, where
    HAProxy routes the reconnect); 4410 "session deleted" (the open session's data was deleted:
    DELETE of its data, the erasure of its user, the retention; in a cluster on whichever node the
    session ran; do not reconnect). In a cluster an epoch may also be answered with an `error` of
    status 503, code session_moving and `retry_after_s`: resend the same epoch (same `seq`) then.
    A connection without traffic (pings included) for 300 s is dropped. Messages are at most 1 MiB
    and nest at most 64 levels. A connection reads its next message only after answering the
    previous one, so a session's epochs keep their order. Plain HTTP on a WebSocket path gets a 400 problem.
  license:
    name: Proprietary; all rights reserved
  contact:
    name: WiKaF maintainers
    url: https://wikaf.example/
    email: maintainers@wikaf.example
  tags:
    - name: devices
      description: a phone or handheld streams its session's epochs
    - name: operators
      description: live estimates of the sessions of the key's organisation (an admin's, of every session)
channels:
  session:
    address: /v1/sessions/{id}/ws
    title: A device's session
    description: |
      A device streams one session, named in the URL. Once authenticated (the upgrade's header or
      an `auth` message) the connection is attached to the session: `ready`, then `attached`. With
      the key in the header a refusal is the upgrade's answer (401, 403 not_owner, 404
      session_not_found, 409 session_closed, as problems); after an `auth` message it is an `error`
      message. `attach` and `subscribe` are refused here (400 malformed).
    parameters:
      id:
        description: the session's id
    bindings:
      ws:
        method: GET
        headers:
          type: object
          properties:
            Authorization: {type: string, description: "Bearer <key> (optional: else the first message is auth)"}
        bindingVersion: 0.1.0
    messages:
      auth: {$ref: "#/components/messages/Auth"}
      epoch: {$ref: "#/components/messages/EpochMessage"}
      plain_epoch: {$ref: "#/components/messages/PlainEpoch"}
      ready: {$ref: "#/components/messages/Ready"}
      attached: {$ref: "#/components/messages/Attached"}
      estimate: {$ref: "#/components/messages/EstimateMessage"}
      error: {$ref: "#/components/messages/Error"}
  feed:
    address: /v1/ws
    title: The operators' feed
    description: |
      Operators and admins `subscribe` to every new estimate: an operator to those of its
      organisation's sessions, an admin to every session's. An open session that is deleted,
      erased or expired by the retention is announced as `ended`. Devices may still `attach` to a
      session here for one release (deprecated: use the session's endpoint); another
      organisation's session is 404, as one that does not exist.
    bindings:
      ws:
        method: GET
        headers:
          type: object
          properties:
            Authorization: {type: string, description: "Bearer <key> (optional: else the first message is auth)"}
        bindingVersion: 0.1.0
    messages:
      auth: {$ref: "#/components/messages/Auth"}
      subscribe: {$ref: "#/components/messages/Subscribe"}
      attach: {$ref: "#/components/messages/Attach"}
      epoch: {$ref: "#/components/messages/EpochMessage"}
      plain_epoch: {$ref: "#/components/messages/PlainEpoch"}
      ready: {$ref: "#/components/messages/Ready"}
      subscribed: {$ref: "#/components/messages/Subscribed"}
      live: {$ref: "#/components/messages/Live"}
      ended: {$ref: "#/components/messages/Ended"}
      attached: {$ref: "#/components/messages/Attached"}
      estimate: {$ref: "#/components/messages/EstimateMessage"}
      error: {$ref: "#/components/messages/Error"}
operations:
  receiveFromDevice:
    action: receive
    channel: {$ref: "#/channels/session"}
    summary: What a device sends on its session's connection
    tags: [{name: devices}]
    messages:
      - $ref: "#/channels/session/messages/auth"
      - $ref: "#/channels/session/messages/epoch"
      - $ref: "#/channels/session/messages/plain_epoch"
  sendToDevice:
    action: send
    channel: {$ref: "#/channels/session"}
    summary: What the service answers on a session's connection
    tags: [{name: devices}]
    messages:
      - $ref: "#/channels/session/messages/ready"
      - $ref: "#/channels/session/messages/attached"
      - $ref: "#/channels/session/messages/estimate"
      - $ref: "#/channels/session/messages/error"
  receiveFromFeedClient:
    action: receive
    channel: {$ref: "#/channels/feed"}
    summary: What a client sends on the operators' connection
    tags: [{name: operators}]
    messages:
      - $ref: "#/channels/feed/messages/auth"
      - $ref: "#/channels/feed/messages/subscribe"
      - $ref: "#/channels/feed/messages/attach"
      - $ref: "#/channels/feed/messages/epoch"
      - $ref: "#/channels/feed/messages/plain_epoch"
  sendToFeedClient:
    action: send
    channel: {$ref: "#/channels/feed"}
    summary: What the service answers and pushes on the operators' connection
    tags: [{name: operators}]
    messages:
      - $ref: "#/channels/feed/messages/ready"
      - $ref: "#/channels/feed/messages/subscribed"
      - $ref: "#/channels/feed/messages/live"
      - $ref: "#/channels/feed/messages/ended"
      - $ref: "#/channels/feed/messages/attached"
      - $ref: "#/channels/feed/messages/estimate"
      - $ref: "#/channels/feed/messages/error"
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: "wk_<12 hex id>_<64 hex>, in the upgrade's Authorization header or in an auth message"
  messages:
    Auth:
      name: auth
      title: Authenticate
      summary: The key as the first message (or again, to start afresh with another key)
      payload:
        type: object
        additionalProperties: false
        required: [type, key]
        properties:
          type: {const: auth}
          key: {type: string, description: the API key}
          explain: {type: boolean, default: false, description: "session endpoint: add the prefilter's explanation to each estimate"}
    Attach:
      name: attach
      title: Attach to a session (deprecated)
      summary: On /v1/ws, attaches the connection to a session the key may write
      payload:
        type: object
        additionalProperties: false
        required: [type, session_id]
        properties:
          type: {const: attach}
          session_id: {type: string}
          explain: {type: boolean, default: false, description: "add the prefilter's explanation to each estimate"}
    Subscribe:
      name: subscribe
      title: Subscribe to live estimates
      summary: Operator and admin keys; every new estimate of the organisation's sessions (an admin's, every session's) is pushed as live
      payload:
        type: object
        additionalProperties: false
        required: [type]
        properties:
          type: {const: subscribe}
    EpochMessage:
      name: epoch
      title: One epoch, wrapped
      summary: One epoch of the attached session; answered with estimate after the commit
      payload:
        type: object
        additionalProperties: false
        required: [type, epoch]
        properties:
          type: {const: epoch}
          epoch: {$ref: "messages.schema.json#/$defs/Epoch"}
    PlainEpoch:
      name: plain_epoch
      title: One epoch, as it is
      summary: One epoch object without a type; answered with estimate after the commit
      payload: {$ref: "messages.schema.json#/$defs/Epoch"}
    Ready:
      name: ready
      title: Authenticated
      payload:
        type: object
        additionalProperties: false
        required: [type, role]
        properties:
          type: {const: ready}
          role: {type: string, enum: [device, operator, admin]}
    Attached:
      name: attached
      title: Attached to a session
      summary: The connection's epochs go to this session
      payload:
        type: object
        additionalProperties: false
        required: [type, session_id]
        properties:
          type: {const: attached}
          session_id: {type: string}
    Subscribed:
      name: subscribed
      title: Subscribed to live estimates
      payload:
        type: object
        additionalProperties: false
        required: [type]
        properties:
          type: {const: subscribed}
    EstimateMessage:
      name: estimate
      title: The estimate of one epoch
      summary: Sent after the epoch is committed; replayed is true for a seq already stored (answered from storage)
      payload:
        type: object
        additionalProperties: false
        required: [type, session_id, replayed, estimate]
        properties:
          type: {const: estimate}
          session_id: {type: string}
          replayed: {type: boolean}
          estimate: {$ref: "messages.schema.json#/$defs/Estimate"}
    Live:
      name: live
      title: A live estimate of a session in view
      summary: Pushed to subscribers for every new estimate
      payload:
        type: object
        additionalProperties: false
        required: [type, session_id, user, estimate]
        properties:
          type: {const: live}
          session_id: {type: string}
          user: {type: string, description: the session's user}
          estimate: {$ref: "messages.schema.json#/$defs/Estimate"}
    Ended:
      name: ended
      title: A session has ended
      summary: Pushed to subscribers when an open session is deleted (its data), erased with its user, or expired by the retention
      payload:
        type: object
        additionalProperties: false
        required: [type, session_id, reason]
        properties:
          type: {const: ended}
          session_id: {type: string}
          reason: {type: string, enum: [deleted, erased, expired]}
    Error:
      name: error
      title: A refused message
      summary: The message was not handled; the connection stays open
      payload:
        type: object
        additionalProperties: false
        required: [type, status, code, detail]
        properties:
          type: {const: error}
          status: {type: integer, enum: [400, 401, 403, 404, 409, 422, 429, 500, 503]}
          code:
            description: "a problem code of the REST API (messages.schema.json Problem.code), or not_attached: an epoch before attach"
            anyOf:
              - $ref: "messages.schema.json#/$defs/Problem/properties/code"
              - const: not_attached
          detail: {type: string}
          retry_after_s: {type: number, minimum: 0, description: "429: seconds until the key's bucket has a token again; 503 session_moving: when to resend"}
