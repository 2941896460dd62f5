//! Opening the ports of [`ZenohPorts`]: the connect-time type check against the peers' liveliness
//! tokens, each port's own token, and the `PortProvider` implementation.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

use rt_executor::port::{
    PortDecl, PortOpenError, PortProvider, RawClient, RawPublisher, RawServer, RawSubscriber,
    ServiceDecl, Wake,
};
use zenoh::Wait;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::sample::SampleKind;

use super::parts::Keep;
use super::ports::{Shared, ZenohPorts};
use super::wire::{self, Role};
use super::{client, publisher, server, subscriber};
use crate::common::{
    Payload, TypeKey, incompatible, max_request_bytes, max_response_bytes, open_err, resolve,
};
use crate::table::Endpoint;

impl Shared {
    fn zerr(me: &Endpoint, what: &str, e: impl std::fmt::Display) -> PortOpenError {
        open_err(me, format!("Zenoh refused {what}: {e}"))
    }

    /// Looks up the type tokens of `peer` (in `role`) that exist now; another type than `mine`
    /// is an error naming both ports.
    fn check_peer(
        &self,
        me: &Endpoint,
        mine: &TypeKey,
        role: Role,
        peer: &Endpoint,
        me_is_source: bool,
    ) -> Result<(), PortOpenError> {
        let replies = self
            .session
            .liveliness()
            .get(self.keys.token_pattern(role, peer))
            .timeout(self.peer_wait)
            .wait()
            .map_err(|e| Self::zerr(me, "a type look-up", e))?;
        while let Ok(reply) = replies.recv() {
            if let Ok(s) = reply.result()
                && let Some(theirs) = self.keys.parse_token(role, peer, s.key_expr().as_str())
                && theirs != *mine
            {
                return Err(incompatible(
                    me,
                    mine,
                    peer.to_string(),
                    &theirs,
                    me_is_source,
                ));
            }
        }
        Ok(())
    }

    /// Checks every peer now, then watches for peers that appear later with another type.
    fn check_peers(
        &self,
        me: &Endpoint,
        mine: &TypeKey,
        role: Role,
        peers: &[Endpoint],
        me_is_source: bool,
    ) -> Result<Vec<Subscriber<()>>, PortOpenError> {
        for p in peers {
            self.check_peer(me, mine, role, p, me_is_source)?;
        }
        let present = Arc::new(Mutex::new(std::collections::BTreeSet::new()));
        self.presence
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(me.clone(), present.clone());
        let mut watch = Vec::with_capacity(peers.len());
        for p in peers {
            let keys = self.keys.clone();
            let stats = self.stats.clone();
            let present = present.clone();
            let (me2, mine2, p2) = (me.clone(), mine.clone(), p.clone());
            let sub = self
                .session
                .liveliness()
                .declare_subscriber(self.keys.token_pattern(role, p))
                .history(true)
                .callback(move |s| {
                    let Some(theirs) = keys.parse_token(role, &p2, s.key_expr().as_str()) else {
                        return;
                    };
                    let mut g = present.lock().unwrap_or_else(|p| p.into_inner());
                    if s.kind() == SampleKind::Delete {
                        g.remove(&p2);
                    } else if theirs == mine2 {
                        g.insert(p2.clone());
                    } else {
                        drop(g);
                        stats.incompatible_peers.fetch_add(1, Ordering::Relaxed);
                        let e = incompatible(&me2, &mine2, p2.to_string(), &theirs, me_is_source);
                        tracing::error!("{e}; what it sends is refused and counted as malformed");
                    }
                })
                .wait()
                .map_err(|e| Self::zerr(me, "a type watch", e))?;
            watch.push(sub);
        }
        Ok(watch)
    }

    fn token(
        &self,
        me: &Endpoint,
        role: Role,
        t: &TypeKey,
    ) -> Result<LivelinessToken, PortOpenError> {
        self.session
            .liveliness()
            .declare_token(self.keys.token(role, me, t))
            .wait()
            .map_err(|e| Self::zerr(me, "the type token", e))
    }
}

impl PortProvider for ZenohPorts {
    fn open_publisher(
        &self,
        component: &str,
        decl: &PortDecl,
    ) -> Result<Box<dyn RawPublisher>, PortOpenError> {
        let sh = &self.shared;
        let me = &resolve::output(&sh.table, component, decl)?;
        let tk = TypeKey::of_payload(&decl.payload);
        let inputs = sh.table.inputs_of(me).to_vec();
        let watch = sh.check_peers(me, &tk, Role::Input, &inputs, true)?;
        let token = sh.token(me, Role::Output, &tk)?;
        let publisher = sh
            .session
            .declare_publisher(sh.keys.data(me))
            .congestion_control(sh.congestion)
            .wait()
            .map_err(|e| Shared::zerr(me, "the publisher", e))?;
        Ok(Box::new(publisher::ZenohPublisher::new(
            publisher,
            wire::type_hash(&tk),
            Payload::of(decl),
            Keep::new(token, watch, sh.session.clone()),
        )))
    }

    fn open_subscriber(
        &self,
        component: &str,
        decl: &PortDecl,
        wake: Option<Wake>,
    ) -> Result<Box<dyn RawSubscriber>, PortOpenError> {
        let sh = &self.shared;
        let input = resolve::input(
            &sh.table,
            component,
            decl,
            wake.is_some(),
            sh.dispatcher.running(),
        )?;
        let (me, outputs) = (&input.me, &input.outputs);
        let tk = TypeKey::of_payload(&decl.payload);
        let watch = sh.check_peers(me, &tk, Role::Output, outputs, false)?;
        let max_bytes = Payload::of(decl).max_bytes();
        let inbox =
            subscriber::Inbox::new(outputs.len(), input.policy, wire::type_hash(&tk), max_bytes);
        let reg = wake.map(|w| sh.dispatcher.register(w));
        let mut subs = Vec::with_capacity(outputs.len());
        for (i, o) in outputs.iter().enumerate() {
            let cb =
                subscriber::callback(inbox.clone(), i, reg.as_ref().map(|r| r.entry().clone()));
            let s = sh
                .session
                .declare_subscriber(sh.keys.data(o))
                .callback(cb)
                .wait()
                .map_err(|e| Shared::zerr(me, "the subscriber", e))?;
            subs.push(s);
        }
        let token = sh.token(me, Role::Input, &tk)?;
        Ok(Box::new(subscriber::ZenohSubscriber::new(
            inbox,
            subs,
            reg,
            Keep::new(token, watch, sh.session.clone()),
        )))
    }

    fn open_server(
        &self,
        component: &str,
        decl: &ServiceDecl,
        wake: Wake,
    ) -> Result<Box<dyn RawServer>, PortOpenError> {
        let sh = &self.shared;
        let provided = resolve::provided(&sh.table, component, decl, sh.dispatcher.running())?;
        let me = &provided.me;
        let tk = TypeKey::of_service(decl);
        let watch = sh.check_peers(me, &tk, Role::Required, &provided.callers, false)?;
        let backlog = server::Backlog::new();
        let reg = sh.dispatcher.register(wake);
        let entry = reg.entry().clone();
        let b = backlog.clone();
        let queryable = sh
            .session
            .declare_queryable(sh.keys.service(me))
            .callback(move |q| {
                if b.push(q) {
                    entry.signal();
                }
            })
            .wait()
            .map_err(|e| Shared::zerr(me, "the queryable", e))?;
        let token = sh.token(me, Role::Provided, &tk)?;
        Ok(Box::new(server::ZenohServer::new(
            backlog,
            queryable,
            server::Limits {
                methods: decl.methods.len(),
                max_request: max_request_bytes(&decl.methods),
                max_response: max_response_bytes(&decl.methods),
                type_hash: wire::type_hash(&tk),
            },
            reg,
            Keep::new(token, watch, sh.session.clone()),
        )))
    }

    fn open_client(
        &self,
        component: &str,
        decl: &ServiceDecl,
    ) -> Result<Box<dyn RawClient>, PortOpenError> {
        let sh = &self.shared;
        let required = resolve::required(&sh.table, component, decl)?;
        let (me, provided) = (&required.me, &required.provided);
        let tk = TypeKey::of_service(decl);
        let watch = sh.check_peers(
            me,
            &tk,
            Role::Provided,
            std::slice::from_ref(provided),
            true,
        )?;
        let querier = sh
            .session
            .declare_querier(sh.keys.service(provided))
            .target(QueryTarget::BestMatching)
            .consolidation(ConsolidationMode::None)
            .timeout(sh.query_timeout)
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| Shared::zerr(me, "the querier", e))?;
        let token = sh.token(me, Role::Required, &tk)?;
        Ok(Box::new(client::ZenohClient::new(
            querier,
            decl.methods.clone(),
            required.caller,
            wire::type_hash(&tk),
            Keep::new(token, watch, sh.session.clone()),
        )))
    }
}
