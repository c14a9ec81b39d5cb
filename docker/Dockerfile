# WiKaF service image: Debian 12, dependencies and build by the same set-up script as the README.
#   docker build -f docker/Dockerfile -t wikaf .
#   docker run -p 8080:8080 -v wikaf-data:/var/lib/wikaf wikaf
FROM debian:12
WORKDIR /src/wikaf
COPY . .
RUN bash scripts/setup.sh Release \
 && install -m 0755 build/server/wikaf /usr/local/bin/wikaf \
 && mkdir -p /usr/local/share/wikaf && cp -r rules /usr/local/share/wikaf/rules \
 && mkdir -p /var/lib/wikaf
ENV WIKAF_DB=/var/lib/wikaf/wikaf.db \
    WIKAF_LISTEN=0.0.0.0:8080 \
    WIKAF_RULES_DIR=/usr/local/share/wikaf/rules
VOLUME /var/lib/wikaf
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=3s CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /readyz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q ' 200 ' <&3"]
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/wikaf", "serve"]
